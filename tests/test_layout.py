"""The package's layout, read from the source: imports run one way, privates stay home.

Every ``import`` and ``from ... import`` counts, at module level or inside a
function.  A module's *subpackage* is its first folder under
``sklearn_scenecrf`` (the root's own modules form the root).  Shared private
helpers live in ``sklearn_scenecrf.utils`` (as ``sklearn.utils`` does) and
``sklearn_scenecrf._version``; anything else private is used only inside its
own subpackage.
"""

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "sklearn_scenecrf"
SHARED_PRIVATE = ("sklearn_scenecrf.utils", "sklearn_scenecrf._version")


def _modules():
    """``{dotted name: (path, is_package)}`` of every module of the package."""
    out = {}
    for path in PACKAGE.rglob("*.py"):
        parts = ("sklearn_scenecrf",) + path.relative_to(PACKAGE).with_suffix("").parts
        is_package = parts[-1] == "__init__"
        out[".".join(parts[:-1] if is_package else parts)] = (path, is_package)
    return out


MODULES = _modules()


def _imports(name):
    """``[(line, imported module, imported name or None)]`` of one module."""
    path, is_package = MODULES[name]
    tree = ast.parse(path.read_text(), filename=str(path))
    here = name.split(".") if is_package else name.split(".")[:-1]
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name, None) for a in node.names
                    if a.name.split(".")[0] == "sklearn_scenecrf"]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = here[:len(here) - (node.level - 1)]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            if module.split(".")[0] != "sklearn_scenecrf":
                continue
            for a in node.names:
                sub = f"{module}.{a.name}"
                # ``from pkg import module`` imports the module, not a name of pkg
                out.append((node.lineno, sub, None) if sub in MODULES
                           else (node.lineno, module, a.name))
    return out


def _subpackage(module):
    parts = module.split(".")
    if len(parts) > 1 and f"sklearn_scenecrf.{parts[1]}" in MODULES and \
            MODULES[f"sklearn_scenecrf.{parts[1]}"][1]:
        return parts[1]
    return ""  # the root's own modules


def _graph(key):
    """Edges between modules (or subpackages), each with where it was seen."""
    edges = {}
    for name in MODULES:
        for line, module, _ in _imports(name):
            # importing a.b.c runs a and a.b too; the edge to the module itself is enough,
            # as every package's __init__ is a node of its own
            target = module if module in MODULES else module.rpartition(".")[0]
            a, b = key(name), key(target)
            if a != b:
                edges.setdefault(a, {}).setdefault(b, f"{name}:{line}")
    return edges


def _cycle(edges):
    """One cycle of the graph as a list of nodes, or None."""
    state = {}

    def visit(node, stack):
        state[node] = "open"
        stack.append(node)
        for nxt in edges.get(node, {}):
            if state.get(nxt) == "open":
                return stack[stack.index(nxt):] + [nxt]
            if nxt not in state:
                found = visit(nxt, stack)
                if found:
                    return found
        state[node] = "done"
        stack.pop()
        return None

    for node in list(edges):
        if node not in state:
            found = visit(node, [])
            if found:
                return found
    return None


def _describe(cycle, edges):
    return " -> ".join(f"{a} ({edges[a][b]})" for a, b in zip(cycle, cycle[1:])) + \
        f" -> {cycle[-1]}"


def test_the_checks_see_the_package():
    # a walk that found nothing would pass every check below
    assert len(MODULES) > 40
    assert "sklearn_scenecrf.inference._registry" in MODULES
    assert any(m == "sklearn_scenecrf.crf" for _, m, _ in _imports(
        "sklearn_scenecrf.inference._mip"))


def test_no_import_cycle_between_modules():
    edges = _graph(lambda m: m)
    cycle = _cycle(edges)
    assert cycle is None, f"import cycle: {_describe(cycle, edges)}"


def test_no_import_cycle_between_subpackages():
    # the root's __init__ imports every subpackage to re-export them; leave it out
    edges = _graph(lambda m: _subpackage(m) or m)
    edges.pop("sklearn_scenecrf", None)
    cycle = _cycle(edges)
    assert cycle is None, f"subpackages import each other: {_describe(cycle, edges)}"


def _private(dotted):
    return any(part.startswith("_") and not part.startswith("__")
               for part in dotted.split(".")[1:])


@pytest.mark.parametrize("name", sorted(MODULES))
def test_no_private_name_crosses_a_subpackage(name):
    home = _subpackage(name)
    bad = []
    for line, module, imported in _imports(name):
        if _subpackage(module) == home or module.startswith(SHARED_PRIVATE):
            continue
        if _private(module) or (imported and imported.startswith("_")
                                and imported != "__version__"):
            bad.append(f"line {line}: {module}" + (f".{imported}" if imported else ""))
    assert not bad, f"{name} imports private names of other subpackages: {bad}"


def test_the_cycle_finder_finds_cycles():
    edges = {"a": {"b": "a:1"}, "b": {"c": "b:1"}, "c": {"a": "c:1"}, "d": {"a": "d:1"}}
    assert _cycle(edges) in (["a", "b", "c", "a"], ["b", "c", "a", "b"], ["c", "a", "b", "c"])
    assert _cycle({"a": {"b": "a:1"}, "b": {}}) is None


def test_ruff_is_clean():
    """``ruff check .`` with the configuration of ``pyproject.toml`` finds nothing."""
    import shutil
    import subprocess
    import sys

    ruff = shutil.which("ruff", path=str(Path(sys.executable).parent)) or shutil.which("ruff")
    if ruff is None:
        pytest.skip("ruff is not installed: pip install -e '.[dev]'")
    root = PACKAGE.parent
    done = subprocess.run([ruff, "check", "--no-cache", "--output-format", "concise", "."],
                          cwd=root, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout[-5000:] + done.stderr[-2000:]


@pytest.mark.parametrize("old, new", [("classifier", "model"), ("qpbo", "inference"),
                                      ("reproduce", "experiments"), ("scene", "pointcloud"),
                                      ("datasets.cornell", "datasets")])
def test_the_flat_layout_paths_still_import_and_warn(old, new):
    import importlib
    import sys

    sys.modules.pop(f"sklearn_scenecrf.{old}", None)  # imported once: the warning is once
    with pytest.warns(FutureWarning, match=f"sklearn_scenecrf.{old} has moved.*"
                                           f"sklearn_scenecrf.{new}"):
        module = importlib.import_module(f"sklearn_scenecrf.{old}")
    public = importlib.import_module(f"sklearn_scenecrf.{new}")
    names = [n for n in getattr(module, "__all__", []) if n in public.__all__]
    assert names and all(getattr(module, n) is getattr(public, n) for n in names)
