"""
mkdocs hook: generate the API reference from the package's modules at build time.

Every public module of ``sb3_rank2reward`` (found on disk: each ``.py`` file of a folder with ``__init__.py``,
none whose name starts with ``_``) gets a page ``api/<dotted/path>.md`` holding a mkdocstrings directive, and
the ``API reference`` entry of the nav is replaced by these pages, grouped by subpackage. A module added later
appears without any edit to the docs. A package's page shows its docstring and links to the names it re-exports
(``__all__``); their documentation lives on the page of the module that defines them.
"""

from __future__ import annotations

import ast
import importlib.util
import re
from pathlib import Path
from typing import Any

import griffe
from mkdocs.config.defaults import MkDocsConfig
from mkdocs.exceptions import PluginError
from mkdocs.structure.files import File, Files

PACKAGE = "sb3_rank2reward"
NAV_TITLE = "API reference"
API_DIR = "api"
ROLE = re.compile(r":[a-z]+:`~?([\w.]+)`")  # Sphinx roles, shown as plain code in the overview


def package_root() -> Path:
    """The package's source folder, found without importing it."""
    spec = importlib.util.find_spec(PACKAGE)
    if spec is None or not spec.submodule_search_locations:
        raise PluginError(f"cannot find the package {PACKAGE}: install it (pip install -e .)")
    return Path(next(iter(spec.submodule_search_locations)))


def public_modules(root: Path) -> list[tuple[str, Path]]:
    """
    Every public module and subpackage, as ``(dotted name, file)``, in alphabetical order.

    :param root: the package's folder
    """
    found = []
    for file in sorted(root.rglob("*.py")):
        parts = file.relative_to(root).with_suffix("").parts
        folders = parts[:-1]
        if any(part.startswith("_") for part in folders) or "__pycache__" in folders:
            continue
        if not all((root.joinpath(*folders[: i + 1]) / "__init__.py").is_file() for i in range(len(folders))):
            continue  # not importable as a submodule
        if parts[-1] == "__init__":
            name = ".".join((PACKAGE, *folders))
        elif parts[-1].startswith("_"):
            continue
        else:
            name = ".".join((PACKAGE, *parts))
        found.append((name, file))
    return sorted(found)


def _read(file: Path) -> ast.Module:
    try:
        return ast.parse(file.read_text(encoding="utf-8"), filename=str(file))
    except SyntaxError as error:
        raise PluginError(f"{file}: cannot be parsed for the API reference: {error}") from error


def summary(file: Path) -> str:
    """
    The first paragraph of a module's docstring, in one line (empty if it has none).

    :param file: the module's source file
    """
    doc = ast.get_docstring(_read(file)) or ""
    return " ".join(line.strip() for line in doc.strip().split("\n\n", 1)[0].split("\n"))


def reexports(package: griffe.Module) -> list[tuple[str, str | None]]:
    """
    The names a package lists in ``__all__``, each with the path of the object the docs render for it (``None``
    for one the docs do not render: a constant without a docstring, or an object from another package).

    :param package: the package, loaded by griffe
    """
    found = []
    for name in package.exports or []:
        target = None
        try:
            member = package[name]
            obj = member.final_target if member.is_alias else member
            if obj.path.startswith(PACKAGE) and (obj.is_module or (obj.docstring and obj.docstring.value.strip())):
                target = obj.path
        except (KeyError, griffe.AliasResolutionError, griffe.CyclicAliasError):
            pass
        found.append((str(name), target))
    return found


def page_path(name: str, file: Path) -> str:
    """
    Where a module's page goes: ``api/sb3_rank2reward/video/reader.md``, ``api/sb3_rank2reward/video/index.md``.

    :param name: the dotted module name
    :param file: its source file
    """
    parts = name.split(".")
    if file.name == "__init__.py":
        return "/".join((API_DIR, *parts, "index.md"))
    return "/".join((API_DIR, *parts)) + ".md"


def module_page(name: str, file: Path, modules: list[tuple[str, Path]], package: griffe.Module | None) -> str:
    """
    The Markdown of a module's page.

    :param name: the dotted module name
    :param file: its source file
    :param modules: every public module
    :param package: for packages, the package loaded by griffe
    """
    if file.name != "__init__.py":
        return f"::: {name}\n"
    lines = [f"::: {name}", "    options:", "      members: false", ""]
    exported = reexports(package) if package is not None else []
    if exported:
        lines += ["Names it exports (`__all__`), documented where they are defined:", ""]
        lines += [f"- [`{export}`][{target}]" if target else f"- `{export}`" for export, target in exported]
        lines.append("")
    submodules = [n for n, _ in modules if n.rsplit(".", 1)[0] == name and n != name]
    if submodules:
        lines += ["Modules:", ""]
        lines += [f"- [`{n}`][{n}]" for n in submodules]
        lines.append("")
    return "\n".join(lines)


def index_page(modules: list[tuple[str, Path]]) -> str:
    """
    The Markdown of the reference's overview page: one row per module with its summary.

    :param modules: every public module
    """
    lines = [
        "# API reference",
        "",
        "Generated from the docstrings of every public module at build time. The main names are importable",
        f"from the package itself (`from {PACKAGE} import Ranker, fit_ranker, ...`).",
        "",
        "| module | what it holds |",
        "|---|---|",
    ]
    for name, file in modules:
        text = ROLE.sub(lambda m: f"`{m.group(1).rsplit('.', 1)[-1]}`", summary(file)).replace("|", "\\|")
        lines.append(f"| [`{name}`][{name}] | {text} |")
    return "\n".join(lines) + "\n"


def nav_entries(modules: list[tuple[str, Path]], package: str = PACKAGE) -> list[Any]:
    """
    The nav of a package: its page, its modules, then a section per subpackage.

    :param modules: every public module
    :param package: the package whose entries to list
    """
    files = dict(modules)
    children = [n for n in files if n.rsplit(".", 1)[0] == package and n != package]
    entries: list[Any] = [{f"{package.rsplit('.', 1)[-1]} (package)": page_path(package, files[package])}]
    for name in children:
        if files[name].name != "__init__.py":
            entries.append({name.rsplit(".", 1)[-1]: page_path(name, files[name])})
    for name in children:
        if files[name].name == "__init__.py":
            entries.append({name.rsplit(".", 1)[-1]: nav_entries(modules, name)})
    return entries


def on_config(config: MkDocsConfig, **kwargs: Any) -> MkDocsConfig:
    """Replace the nav's API entry by the generated pages."""
    nav = config.nav or []
    for i, entry in enumerate(nav):
        if isinstance(entry, dict) and NAV_TITLE in entry:
            nav[i] = {NAV_TITLE: [f"{API_DIR}/index.md", *nav_entries(public_modules(package_root()))]}
            break
    else:
        raise PluginError(f"mkdocs.yml: the nav needs an entry '{NAV_TITLE}: {API_DIR}/index.md' for the hook to fill")
    return config


def on_files(files: Files, config: MkDocsConfig, **kwargs: Any) -> Files:
    """Add a page per module, and the overview."""
    modules = public_modules(package_root())
    pages: dict[str, str] = {f"{API_DIR}/index.md": index_page(modules)}
    loaded = griffe.load(PACKAGE, search_paths=[str(package_root().parent)], resolve_aliases=True)
    for name, file in modules:
        package = None
        if file.name == "__init__.py":
            package = loaded if name == PACKAGE else loaded[name.removeprefix(PACKAGE + ".")]
        pages[page_path(name, file)] = module_page(name, file, modules, package)
    for path, content in pages.items():
        if files.get_file_from_path(path) is not None:
            raise PluginError(f"docs/{path} exists, but the API reference generates it: remove the file")
        files.append(File.generated(config, path, content=content))
    return files
