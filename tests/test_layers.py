"""The package's layering: imports flow one way, from the commands down to the base, and never in a
circle. Every import counts, at module level or inside a function (a deferred import is still a
dependency); only imports for type checking (``if TYPE_CHECKING:``) do not."""

import ast
from pathlib import Path

import pytest

import pamarm

ROOT = Path(pamarm.__file__).resolve().parent

#: Lowest first; a module may import its own layer and the ones below.
LAYERS = (
    ("base", ("pamarm._version", "pamarm._jit", "pamarm._files", "pamarm._interrupt", "pamarm._text", "pamarm.errors",
              "pamarm.units", "pamarm.metrics")),
    ("models", ("pamarm.models",)),
    ("control", ("pamarm.control", "pamarm._laws")),
    ("parameters", ("pamarm.params", "pamarm._keys")),
    ("simulation", ("pamarm.sim", "pamarm.cost")),
    ("input and output", ("pamarm.io",)),
    ("figures", ("pamarm.plotting", "pamarm.figures", "pamarm._display")),
    ("studies and runtime", ("pamarm.study", "pamarm.runtime", "pamarm._progress", "pamarm.results", "pamarm.envs",
                             "pamarm.interop")),
    # the faces: the command line, the Python API (the package itself), the explorer
    ("commands and the API", ("pamarm", "pamarm.commands", "pamarm.cli", "pamarm.__main__", "pamarm.api",
                              "pamarm.explore")),
)


def module_name(path: Path) -> str:
    parts = ["pamarm", *path.relative_to(ROOT).with_suffix("").parts]
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {module_name(p): p for p in sorted(ROOT.rglob("*.py"))}


def layer_of(module: str) -> int:
    best, level = -1, None
    for i, (_, prefixes) in enumerate(LAYERS):
        for prefix in prefixes:
            if (module == prefix or module.startswith(prefix + ".")) and len(prefix) > best:
                best, level = len(prefix), i
    if level is None:
        raise AssertionError(f"{module} is in no layer of tests/test_layers.py")
    return level


def _type_checking_only(node: ast.If) -> bool:
    test = node.test
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def imports(module: str) -> set[str]:
    """The pamarm modules ``module`` imports (resolved to modules, not names in them)."""
    tree = ast.parse(MODULES[module].read_text())
    package = module if MODULES[module].name == "__init__.py" else module.rsplit(".", 1)[0]
    found: set[str] = set()

    def visit(node):
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and _type_checking_only(child):
                for other in child.orelse:
                    visit_stmt(other)
                continue
            visit_stmt(child)

    def visit_stmt(node):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split(".")[0] == "pamarm":
                    found.add(alias.name)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(package.split(".")[: len(package.split(".")) - node.level + 1] + ([base] if base else []))
            if base.split(".")[0] != "pamarm":
                return
            for alias in node.names:
                candidate = f"{base}.{alias.name}"
                found.add(candidate if candidate in MODULES else base)
        visit(node)

    visit(tree)
    return {m for m in found if m != module}


#: The one deliberate exception: a result's views (``.plot()``, ``.to_pandas()``, its notebook
#: ``repr``) reach the figures layer on demand, as pandas' ``DataFrame.plot`` reaches
#: ``pandas.plotting``; nothing in the simulation layer uses them.
VIEWS = {("pamarm.sim.result", "pamarm._display")}

GRAPH = {m: {t for t in imports(m) if (m, t) not in VIEWS} for m in MODULES}


def test_the_view_exception_is_only_the_result_views():
    for m, t in VIEWS:
        assert t in imports(m), f"{m} no longer imports {t}: drop the exception"
        text = MODULES[m].read_text()  # deferred, inside the view methods: never at module level
        assert f"\nfrom {t} import" not in text and f"\nimport {t}" not in text, f"{m} imports {t} at module level"


def test_every_module_is_in_a_layer():
    for m in MODULES:
        layer_of(m)


def test_no_module_imports_a_higher_layer():
    upward = [f"{m} ({LAYERS[layer_of(m)][0]}) imports {t} ({LAYERS[layer_of(t)][0]})"
              for m, targets in GRAPH.items() for t in sorted(targets) if layer_of(t) > layer_of(m)]
    assert not upward, "\n".join(upward)


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle of ``graph`` (as the list of modules on it), or None."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def dfs(m):
        state[m] = 1
        stack.append(m)
        for t in sorted(graph.get(m, ())):
            if state.get(t) == 1:
                return stack[stack.index(t):] + [t]
            if t not in state:
                cycle = dfs(t)
                if cycle:
                    return cycle
        stack.pop()
        state[m] = 2
        return None

    for m in sorted(graph):
        if m not in state:
            cycle = dfs(m)
            if cycle:
                return cycle
    return None


def test_no_import_circles():
    cycle = find_cycle(GRAPH)
    assert cycle is None, " -> ".join(cycle)


def test_the_checks_catch_what_they_are_for():
    # a circle and an upward import, planted in a copy of the graph, are found
    graph = {m: set(t) for m, t in GRAPH.items()}
    graph["pamarm.sim.reference"].add("pamarm.sim.engine")
    graph["pamarm.sim.engine"].add("pamarm.sim.reference")
    assert find_cycle(graph) is not None
    assert layer_of("pamarm.io.output") < layer_of("pamarm.plotting")
    assert layer_of("pamarm.sim.kernel") < layer_of("pamarm.study.sweep")
    with pytest.raises(AssertionError):
        layer_of("numpy")


def test_deferred_and_type_checking_imports_are_told_apart():
    # control reads the rig by attribute and imports the parameter sets only for type checking
    assert "pamarm.params" not in GRAPH["pamarm.control.laws"]
    # a deferred import is a dependency: the engine reaches the reference solver inside simulate()
    assert "pamarm.sim.reference" in GRAPH["pamarm.sim.engine"]
