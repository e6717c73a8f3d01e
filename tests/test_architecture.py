"""The package's structure: its import graph has no cycle, nothing imports the CLI, layers only import downward."""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "sb3_rank2reward"
ROOT = "sb3_rank2reward"


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def _resolve(name: str) -> str | None:
    """The package module an imported name lives in (``a.b.c`` may be module ``a.b`` and attribute ``c``)."""
    while name and name not in MODULES:
        name = name.rpartition(".")[0]
    return name or None


def _is_type_checking(node: ast.If) -> bool:
    test = node.test
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def imports_of(module: str) -> dict[str, list[tuple[str, int, bool]]]:
    """``{imported module: [(how, line, at module level)]}`` for one module, leaving out TYPE_CHECKING blocks."""
    tree = ast.parse(MODULES[module].read_text())
    found: dict[str, list[tuple[str, int, bool]]] = {}

    def visit(node: ast.AST, top: bool) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and _is_type_checking(child):
                continue
            nested = top and not isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda)
            targets: list[str] = []
            if isinstance(child, ast.Import):
                targets = [alias.name for alias in child.names]
            elif isinstance(child, ast.ImportFrom) and child.module and child.level == 0:
                targets = [f"{child.module}.{alias.name}" for alias in child.names]
            for target in targets:
                if target.startswith(ROOT):
                    resolved = _resolve(target)
                    # importing a.b.c runs the package a.b's __init__ first (the root's is left out: it is the top)
                    parts = (resolved or "").split(".")
                    for depth in range(2, len(parts) + 1):
                        imported = ".".join(parts[:depth])
                        if imported in MODULES and imported != module and not module.startswith(imported + "."):
                            found.setdefault(imported, []).append((target, child.lineno, top))
            visit(child, nested)

    visit(tree, True)
    return found


GRAPH = {m: imports_of(m) for m in MODULES}


def find_cycle(graph: dict[str, dict]) -> list[str] | None:
    """One import cycle, as the list of modules along it, or ``None``."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def walk(node: str) -> list[str] | None:
        state[node] = 1
        stack.append(node)
        for nxt in graph[node]:
            if state.get(nxt) == 1:
                return [*stack[stack.index(nxt):], nxt]
            if nxt not in state and (cycle := walk(nxt)):
                return cycle
        stack.pop()
        state[node] = 2
        return None

    for node in graph:
        if node not in state and (cycle := walk(node)):
            return cycle
    return None


def test_the_imports_have_no_cycle_even_counting_imports_inside_functions():
    cycle = find_cycle(GRAPH)
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


def test_no_module_of_the_package_imports_the_cli():
    cli = f"{ROOT}.cli"
    importers = [m for m, deps in GRAPH.items() if not (m == cli or m.startswith(cli + "."))
                 and any(d == cli or d.startswith(cli + ".") for d in deps)]
    assert importers == []


def test_a_cycle_is_found_when_there_is_one():
    assert find_cycle({"a": {"b": []}, "b": {"c": []}, "c": {"a": []}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b": []}, "b": {}}) is None


def test_every_folder_of_the_package_says_what_lives_there_and_what_may_import_it():
    for init in sorted(PACKAGE.glob("*/__init__.py")):
        doc = ast.get_docstring(ast.parse(init.read_text())) or ""
        assert doc, f"{init}: no docstring saying what lives there"
        says_importers = "imported by" in doc.lower() or "nothing in the package imports" in doc.lower()
        assert says_importers, f"{init.parent.name}/: its docstring does not say what may import it"
    folders = {p.parent.name for p in PACKAGE.glob("*/*.py")} - {"__pycache__"}
    assert folders == {p.parent.name for p in PACKAGE.glob("*/__init__.py")}, "a folder without __init__.py"

REPO = PACKAGE.parent
STUDIES = REPO / "studies"


def _top_level_imports(path: Path) -> list[tuple[str, int]]:
    """The top-level names a file imports (``a`` of ``import a.b`` and ``from a.b import c``), anywhere in it."""
    found = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found += [(alias.name.split(".")[0], node.lineno) for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.append((node.module.split(".")[0], node.lineno))
    return found


def test_neither_the_package_nor_the_maintained_benchmarks_import_a_study():
    """A study (studies/<name>/) is a one-off: nothing the package or the suite needs may depend on it."""
    studies = {"studies"} | {p.stem for p in STUDIES.glob("*/*.py")}
    assert len(studies) > 10, "the studies' scripts were not found"
    importers = []
    for path in [*sorted(PACKAGE.rglob("*.py")), *sorted((REPO / "benchmarks").rglob("*.py"))]:
        text = path.read_text()
        importers += [f"{path.relative_to(REPO)}:{line} imports {name}" for name, line in _top_level_imports(path)
                      if name in studies]
        if "studies" in text and "sys.path" in text:  # a study's folder put on the path
            importers += [f"{path.relative_to(REPO)} puts studies/ on sys.path"
                          for line in text.splitlines() if "sys.path" in line and "studies" in line]
    assert importers == []


def test_each_study_has_its_question_answer_command_and_commit_and_is_in_the_index():
    index = (STUDIES / "README.md").read_text()
    missing = []
    for folder in sorted(p for p in STUDIES.iterdir() if p.is_dir() and not p.name.startswith((".", "_"))):
        readme = folder / "README.md"
        text = readme.read_text() if readme.is_file() else ""
        missing += [f"{folder.name}: {part}" for part in ("**Question.**", "**Answer.**", "**Command**", "commit")
                    if part not in text]
        if f"]({folder.name}/README.md)" not in index:
            missing.append(f"{folder.name}: not in studies/README.md")
    assert missing == []
