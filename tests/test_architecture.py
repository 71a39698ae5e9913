"""The package's layout keeps its promises (docs/architecture.md): imports go one way, from the
command line down to the workbook, and no module imports itself back through another.

The same check from a shell: ``python -m pytest tests/test_architecture.py``.  Every ``import``
statement counts, also those inside functions (a lazy import is still a dependency)."""
from __future__ import annotations

import ast
from pathlib import Path

from conftest import ROOT

PACKAGE = ROOT / "mgdispatch"

#: Layer of each part of the package; a module imports only from its own layer or below.
#: opf and sim share a layer but may not import each other (the simulator knows nothing of Pyomo).
LAYERS = {"mgdispatch": 0, "errors": 0, "versions": 0, "_fs": 0, "stages": 0, "limits": 0, "interrupts": 0,
          "data": 1, "opf": 2, "sim": 2, "studies": 3, "report": 4, "cli": 5, "__main__": 5, "tools": 5}


def module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imports_of(path: Path) -> set[str]:
    """The mgdispatch modules ``path`` imports (resolved: relative imports, ``from x import module``)."""
    name = module_name(path)
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.split(".")[0] == "mgdispatch"}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.split(".")[0] != "mgdispatch":
                continue
            for a in node.names:  # "from .opf import model" imports the module mgdispatch.opf.model
                sub = f"{target}.{a.name}"
                out.add(sub if (ROOT / Path(*sub.split("."))).with_suffix(".py").exists() else target)
    out.discard(name)
    return out


def graph() -> dict[str, set[str]]:
    return {module_name(p): imports_of(p) for p in PACKAGE.rglob("*.py")}


def layer(module: str) -> tuple[str, int]:
    part = module.split(".")[1] if "." in module else "mgdispatch"
    assert part in LAYERS, f"{module}: a new part of the package needs a layer in LAYERS and docs/architecture.md"
    return part, LAYERS[part]


def find_cycle(g: dict[str, set[str]]) -> list[str] | None:
    """One import cycle of the graph (its modules, the first repeated at the end), or None."""
    state: dict[str, int] = {}
    path: list[str] = []

    def visit(m):
        state[m] = 1
        path.append(m)
        for n in sorted(g.get(m, ())):
            if state.get(n) == 1:
                return path[path.index(n):] + [n]
            if n in g and n not in state:
                found = visit(n)
                if found:
                    return found
        path.pop()
        state[m] = 2
        return None

    for m in sorted(g):
        if m not in state:
            found = visit(m)
            if found:
                return found
    return None


def test_no_import_cycles():
    cycle = find_cycle(graph())
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


def test_imports_go_down_the_pipeline():
    bad = []
    for m, deps in graph().items():
        part, rank = layer(m)
        for d in deps:
            dpart, drank = layer(d)
            if drank > rank or (drank == rank and {part, dpart} == {"opf", "sim"}):
                bad.append(f"{m} imports {d}")
            if dpart == "tools" and part not in ("tools", "cli"):
                bad.append(f"{m} imports the developer tool {d} (tools are off the runtime path)")
    assert not bad, bad


def test_the_checker_sees_imports_and_cycles():
    """The checks are not vacuous: lazy imports inside functions are edges, and a cycle planted in
    the real graph (the old io <-> validate one) is found."""
    g = graph()
    assert "mgdispatch.data.xlsx" in g["mgdispatch.data.validate"]
    assert "mgdispatch.tools.bench" in g["mgdispatch.cli"]  # imported inside a subcommand
    g["mgdispatch.data.xlsx"] = g["mgdispatch.data.xlsx"] | {"mgdispatch.data.validate"}
    cycle = find_cycle(g)
    assert cycle is not None and cycle[0] == cycle[-1] and {"mgdispatch.data.validate", "mgdispatch.data.xlsx"} <= set(cycle)


def tree_modules(text: str) -> set[str]:
    """The module paths (relative to mgdispatch/) that docs/architecture.md's tree lists: a folder line
    ends in "/", its entries are indented two spaces more, at any depth."""
    tree = text.split("## The tree, one line per module", 1)[1].split("```")[1]
    listed, folders = set(), []  # folders: (indent, name) of the open folders
    for line in tree.splitlines():
        if not line.strip() or line.strip() == "mgdispatch/":
            continue
        indent = len(line) - len(line.lstrip(" "))
        name = line.strip().split(" ", 1)[0]
        while folders and folders[-1][0] >= indent:
            folders.pop()
        prefix = "".join(f for _, f in folders)
        if name.endswith("/"):
            folders.append((indent, name))
        elif name.endswith(".py"):
            listed.add(prefix + name)
    return listed


def test_docs_architecture_lists_every_module():
    """docs/architecture.md's tree has one line per module, in its folder, and no module that is gone
    (a subpackage's __init__.py is not listed: its folder's line says what it holds)."""
    listed = tree_modules((ROOT / "docs" / "architecture.md").read_text())
    actual = {str(p.relative_to(PACKAGE)) for p in PACKAGE.rglob("*.py") if p.name != "__init__.py" or p.parent == PACKAGE}
    assert listed == actual, (listed ^ actual)


def test_the_tree_reader_sees_nested_folders():
    text = "## The tree, one line per module\n\n```\nmgdispatch/\n  cli.py  x\n  studies/  y\n    run.py  z\n" \
           "    sweep/  w\n      rows.py  v\n    metrics.py  u\n  report/\n    write.py  t\n```\n"
    assert tree_modules(text) == {"cli.py", "studies/run.py", "studies/sweep/rows.py", "studies/metrics.py", "report/write.py"}


def private_uses(path: Path) -> list[str]:
    """Where ``path`` reaches into another module's private (underscore) names: ``from m import _x``
    (a private module such as sim/_arrays is the folder's own; its public names may be aliased
    ``as _x``), or ``Name._x`` on an imported name."""
    tree = ast.parse(path.read_text())
    where = path.relative_to(ROOT) if path.is_relative_to(ROOT) else path.name
    imported, out = set(), []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module != "__future__":
            for a in node.names:
                if a.name.startswith("_") and not a.name.startswith("__"):
                    out.append(f"{where}:{node.lineno} imports {a.name} from {node.module}")
                imported.add(a.asname or a.name)
        elif isinstance(node, ast.Import):
            imported |= {(a.asname or a.name).split(".")[0] for a in node.names}
    for node in ast.walk(tree):
        if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id in imported
                and node.attr.startswith("_") and not node.attr.startswith("__")):
            out.append(f"{where}:{node.lineno} uses {node.value.id}.{node.attr}")
    return out


def test_no_module_uses_another_modules_private_helpers(tmp_path):
    """Issue 25 item 4: a helper two modules share is public in one of them.  Not vacuous: both forms
    are found in a planted file."""
    found = [u for p in sorted(PACKAGE.rglob("*.py")) for u in private_uses(p)]
    assert not found, found
    planted = tmp_path / "planted.py"
    planted.write_text("from .figures import _x\nfrom . import figures\nfigures._y()\n")
    assert [u.split(" ", 1)[1] for u in private_uses(planted)] == ["imports _x from figures", "uses figures._y"]


def mirror_problems(tests: Path) -> list[str]:
    """The test files under ``tests`` whose folder and name do not say the module they test: a file in
    a folder (but contracts/, the files' contracts across the package) sits in the folder of the package
    it tests and is named ``test_<module>[_<topic>].py``, the module's folder name allowed before it
    (tests/studies/sweep/test_sweep_run.py tests studies/sweep/run.py)."""
    bad = []
    seen: dict[str, Path] = {}
    for path in sorted(tests.rglob("test_*.py")):
        rel = path.relative_to(tests)
        if path.name in seen:  # no __init__.py in tests/: pytest imports each file by its name alone
            bad.append(f"tests/{rel.as_posix()}: the same name as tests/{seen[path.name].as_posix()}")
        seen.setdefault(path.name, rel)
        if len(rel.parts) == 1 or rel.parts[0] == "contracts":
            continue
        folder = PACKAGE.joinpath(*rel.parts[:-1])
        modules = {p.stem for p in folder.glob("*.py") if p.name != "__init__.py"} if folder.is_dir() else set()

        def says(name):
            return any(name == m or name.startswith(m + "_") for m in modules)
        name = path.stem.removeprefix("test_")
        if not (says(name) or says(name.removeprefix(folder.name + "_"))):
            bad.append(f"tests/{rel.as_posix()}: names no module of mgdispatch/{'/'.join(rel.parts[:-1])}/")
    return bad


def test_tests_mirror_the_package(tmp_path):
    """Issue 25 item 4: tests mirror the package folders.  Not vacuous: planted files are found."""
    assert mirror_problems(ROOT / "tests") == []
    for rel in ("opf/test_model_ok.py", "opf/test_nothing.py", "nowhere/test_x.py", "studies/sweep/test_sweep_rows.py",
                "studies/mpc/test_run.py", "studies/sweep/test_run.py"):
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text("")
    assert mirror_problems(tmp_path) == ["tests/nowhere/test_x.py: names no module of mgdispatch/nowhere/",
                                         "tests/opf/test_nothing.py: names no module of mgdispatch/opf/",
                                         "tests/studies/sweep/test_run.py: the same name as tests/studies/mpc/test_run.py"]
