"""The documentation: the site builds in strict mode (a broken link or reference fails), the
tutorials run from top to bottom, and the README's Python example is the API and runs."""

import os
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
TUTORIALS = sorted((DOCS / "tutorials").glob("*.ipynb"))
#: a tutorial's budget on a loaded 2-core machine with the kernel cached (they take 5-20 s)
TUTORIAL_TIMEOUT_S = 300


def test_there_are_three_tutorials_in_the_nav():
    nav = (ROOT / "mkdocs.yml").read_text()
    assert len(TUTORIALS) >= 3
    for nb in TUTORIALS:
        assert f"tutorials/{nb.name}" in nav, f"{nb.name} is not in the site's nav"


def test_every_page_is_in_the_nav():
    nav = (ROOT / "mkdocs.yml").read_text()
    for page in DOCS.rglob("*.md"):
        rel = page.relative_to(DOCS).as_posix()
        assert f": {rel}" in nav, f"docs/{rel} is not in the nav of mkdocs.yml (one line adds it)"


def test_site_builds_in_strict_mode(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "PAMARM_DOCS_EXECUTE"}
    env["NO_MKDOCS_2_WARNING"] = "1"
    start = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(tmp_path / "site")],
                       cwd=ROOT, capture_output=True, text=True, timeout=600, env=env)
    assert r.returncode == 0, r.stderr[-4000:]
    site = tmp_path / "site"
    api = (site / "reference" / "api.html").read_text()
    for name in ("load_rig", "simulate", "sweep", "compare", "tune", "reproduce", "to_pandas"):
        assert name in api, f"{name} missing from the API reference"
    commands = (site / "reference" / "commands.html").read_text()
    from pamarm.cli import COMMANDS

    for name in COMMANDS:
        assert f"pamarm {name.replace('_', '-')}" in commands
    assert (site / "tutorials" / "reproduce_paper.html").is_file()
    assert (site / "rigs" / "tomori2013.html").is_file()
    print(f"strict build: {time.perf_counter() - start:.1f} s")


def test_a_broken_link_fails_the_strict_build(tmp_path):
    """The strict build is strict: a page with a dead link does not build."""
    import shutil

    copy = tmp_path / "repo"
    shutil.copytree(ROOT / "docs", copy / "docs", ignore=shutil.ignore_patterns("tutorials"))
    (copy / "docs" / "tutorials").mkdir()
    for nb in TUTORIALS:
        shutil.copy(nb, copy / "docs" / "tutorials" / nb.name)
    for name in ("mkdocs.yml", "CHANGELOG.md"):
        shutil.copy(ROOT / name, copy / name)
    shutil.copytree(ROOT / "benchmarks", copy / "benchmarks", ignore=shutil.ignore_patterns("*.py"))
    (copy / "src" / "pamarm").mkdir(parents=True)
    shutil.copytree(ROOT / "src" / "pamarm" / "rigs", copy / "src" / "pamarm" / "rigs")
    os.symlink(ROOT / "src" / "pamarm" / "api.py", copy / "src" / "pamarm" / "api.py")
    page = copy / "docs" / "cli.md"
    page.write_text(page.read_text() + "\nSee [the missing page](no_such_page.md).\n")
    r = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(tmp_path / "site")],
                       cwd=copy, capture_output=True, text=True, timeout=600,
                       env=dict(os.environ, PYTHONPATH=str(ROOT / "src"), NO_MKDOCS_2_WARNING="1"))
    assert r.returncode != 0 and "no_such_page.md" in r.stderr


@pytest.mark.parametrize("notebook", TUTORIALS, ids=[nb.stem for nb in TUTORIALS])
def test_tutorial_runs(notebook, tmp_path):
    import nbformat
    from nbclient import NotebookClient

    nb = nbformat.read(notebook, as_version=4)
    start = time.perf_counter()
    NotebookClient(nb, timeout=TUTORIAL_TIMEOUT_S, kernel_name="python3",
                   resources={"metadata": {"path": str(tmp_path)}}).execute()
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", []) if o.output_type == "error"]
    assert not errors
    # the tutorials show figures and tables, not only text
    kinds = {k for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", []) for k in o.get("data", {})}
    assert "image/png" in kinds and "text/html" in kinds
    print(f"{notebook.name}: {time.perf_counter() - start:.1f} s")


def _readme_python():
    text = (ROOT / "README.md").read_text()
    return re.findall(r"```python\n(.*?)```", text, flags=re.S)


def test_readme_is_a_front_page_under_10_kb():
    text = (ROOT / "README.md").read_text()
    assert len(text.encode()) < 10_000
    assert text.splitlines()[3:5] == ["make demo    # creates .venv, installs pamarm, reproduces the paper's study "
                                      "(figures, report) into results/",
                                      "make test    # same set-up, then the whole test suite"]
    for page in re.findall(r"\]\((docs/[^)#]+)", text):
        assert (ROOT / page).exists(), f"the README links to {page}, which does not exist"


def test_readme_python_example_is_the_api_and_runs(tmp_path, monkeypatch):
    blocks = _readme_python()
    assert blocks and "import pamarm" in blocks[0]
    assert "pamarm.io.config" not in blocks[0] and "pamarm.sim.engine" not in blocks[0]
    monkeypatch.chdir(tmp_path)
    scope: dict = {}
    exec(compile(blocks[0], "README.md", "exec"), scope)
    assert scope["result"].ok


def test_every_command_line_in_the_docs_parses():
    """The examples in the README and the site use today's options (a renamed option fails here)."""
    import shlex

    from pamarm.cli import build_parser

    parser = build_parser()
    pages = [ROOT / "README.md", *DOCS.rglob("*.md"), *(ROOT / "src" / "pamarm" / "rigs").rglob("README.md"),
             ROOT / "benchmarks" / "README.md"]
    checked = 0
    for page in pages:
        for block in re.findall(r"```[a-z]*\n(.*?)```", page.read_text(), flags=re.S):
            for line in block.replace("\\\n", " ").splitlines():
                for command in line.split(" #")[0].split("&&"):
                    command = command.strip().rstrip("&").strip()
                    if not command.startswith("pamarm "):
                        continue
                    try:
                        parser.parse_args(shlex.split(command)[1:])
                    except SystemExit:
                        pytest.fail(f"{page.relative_to(ROOT)}: {command!r} does not parse")
                    checked += 1
    assert checked >= 40
