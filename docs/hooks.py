"""MkDocs hooks of the documentation site (``mkdocs.yml``: ``hooks: [docs/hooks.py]``).

- Pages that live elsewhere in the repository join the site, so that they are written once: the
  shipped rigs' READMEs (``rigs/<name>.md``), ``benchmarks/README.md`` (``benchmarks.md``) and
  ``CHANGELOG.md`` (``changelog.md``).
- Links between repository files (``../rigs/tomori2013/README.md`` in a docs page,
  ``../../../../docs/muscles.md`` in a rig README) are rewritten to the site's pages, so the same
  Markdown reads right on a repository browser and in the site; a link to anything else that is
  not a page is left as written, and the strict build fails on it.
- ``reference/commands.md`` is generated from the command-line parsers themselves: every
  registered sub-command, with its usage, description and options.
"""

from __future__ import annotations

import argparse
import os
import posixpath
import re
from pathlib import Path

from mkdocs.structure.files import File

ROOT = Path(__file__).resolve().parents[1]
RIGS = ROOT / "src" / "pamarm" / "rigs"
LINK = re.compile(r"(\]\()([^)\s#]+)((?:#[^)\s]*)?\))")


def _external() -> dict[str, tuple[str, Path]]:
    """site path -> (repository path, file) of the pages that live outside docs/."""
    pages = {"benchmarks.md": ("benchmarks/README.md", ROOT / "benchmarks" / "README.md"),
             "changelog.md": ("CHANGELOG.md", ROOT / "CHANGELOG.md")}
    for d in sorted(RIGS.iterdir()):
        if (d / "README.md").is_file():
            pages[f"rigs/{d.name}.md"] = (f"src/pamarm/rigs/{d.name}/README.md", d / "README.md")
    return pages


def _site_path(repo_path: str) -> str | None:
    """The site page (or asset) of a repository path, or None."""
    repo_path = posixpath.normpath(repo_path)
    if repo_path.startswith("docs/"):
        return repo_path[len("docs/"):]
    m = re.fullmatch(r"(?:src/pamarm/)?rigs/([a-z0-9_]+)/README\.md", repo_path)
    if m:
        return f"rigs/{m.group(1)}.md"
    if repo_path.startswith("rigs/") and repo_path.count("/") == 1:  # rigs/<name>/ folder links
        return None
    return {"benchmarks/README.md": "benchmarks.md", "CHANGELOG.md": "changelog.md", "README.md": "index.md"}.get(
        repo_path)


def _rewrite(markdown: str, repo_path: str, site_path: str) -> str:
    here = posixpath.dirname(repo_path)
    site_dir = posixpath.dirname(site_path)

    def fix(m):
        target = m.group(2)
        if "://" in target or target.startswith(("mailto:", "/")):
            return m.group(0)
        page = _site_path(posixpath.join(here, target))
        if page is None:
            return m.group(0)
        return m.group(1) + posixpath.relpath(page, site_dir or ".") + m.group(3)

    return LINK.sub(fix, markdown)


def on_files(files, config):
    for site, (repo, path) in _external().items():
        files.append(File.generated(config, site, content=path.read_text(encoding="utf-8")))
    files.append(File.generated(config, "reference/commands.md", content=commands_page()))
    return files


def on_page_markdown(markdown, page, config, files):
    site = page.file.src_uri
    ext = _external()
    repo = ext[site][0] if site in ext else f"docs/{site}"
    return _rewrite(markdown, repo, site)


def commands_page() -> str:
    """Every sub-command's usage, description and options, from the parsers."""
    from pamarm.cli import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    out = ["# Command reference", "",
           "Generated from the command-line parsers (`pamarm COMMAND --help` prints the same). The conventions "
           "every command follows are in [The command line](../cli.md#conventions).", ""]
    for name, p in sub.choices.items():
        out += [f"## `pamarm {name}`", "", "```", p.format_usage().replace("usage: ", "").strip(), "```", "",
                (p.description or "").strip(), "", "| option | meaning |", "|---|---|"]
        for a in p._actions:
            if isinstance(a, argparse._HelpAction):
                continue
            names = ", ".join(f"`{o}`" for o in a.option_strings) or f"`{a.metavar or a.dest}`"
            if a.option_strings and a.nargs != 0:
                metavar = a.metavar or (("{" + ",".join(a.choices) + "}") if a.choices else a.dest.upper())
                names += f" `{metavar}`"
            help_text = (a.help or "").replace("|", "\\|")
            if a.choices and a.metavar:
                help_text += f" (one of: {', '.join(map(str, a.choices))})"
            out.append(f"| {names} | {help_text} |")
        out.append("")
    return "\n".join(out)
