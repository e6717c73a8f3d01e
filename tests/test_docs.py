"""The documentation site: a strict build, docstrings, and complete CLI and API references."""

from __future__ import annotations

import argparse
import importlib
import inspect
import os
import pkgutil
import re
import subprocess
import sys
from pathlib import Path

import griffe
import pytest

import sb3_rank2reward
from sb3_rank2reward.cli import build_parser

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = "sb3_rank2reward"


def public_module_names() -> list[str]:
    """Every public module of the package (found by import, independently of the docs hook)."""
    names = [PACKAGE]
    for info in pkgutil.walk_packages(sb3_rank2reward.__path__, prefix=f"{PACKAGE}."):
        if not any(part.startswith("_") for part in info.name.split(".")):
            names.append(info.name)
    return sorted(names)


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    """The site built by ``mkdocs build --strict`` into a temporary folder."""
    out = tmp_path_factory.mktemp("site")
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}
    result = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(out)],
                            cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, f"mkdocs build --strict failed:\n{result.stdout[-5000:]}\n{result.stderr[-5000:]}"
    assert "WARNING" not in result.stderr, result.stderr
    return out


def _html(path: Path) -> str:
    assert path.is_file(), f"{path} was not built"
    return path.read_text(encoding="utf-8")


def test_strict_build(site):
    for page in ("index", "method", "guide", "video", "zoo", "cli", "faq", "deviations", "benchmarks", "findings",
                 "api"):
        _html(site / page / "index.html" if page != "index" else site / "index.html")
    method = _html(site / "method" / "index.html")
    assert '<pre class="mermaid">' in method, "the data-flow diagram is not rendered as a mermaid block"
    assert "arithmatex" in method, "the reward formula is not rendered as math"
    assert (site / "images" / "reach_v3_test_curves.png").is_file()
    assert not (site / "hooks").exists(), "the build hooks were copied into the site"


def _is_documented(obj: griffe.Object | griffe.Alias) -> bool:
    return bool(obj.docstring and obj.docstring.value.strip())


def test_public_names_have_docstrings():
    package = griffe.load(PACKAGE, search_paths=[str(ROOT)], resolve_aliases=True)
    missing = []
    for name in sb3_rank2reward.__all__:
        member = package[name]
        target = member.final_target if member.is_alias else member
        if not _is_documented(target):
            missing.append(f"{PACKAGE}.{name} (exported by __all__)")
    for module_name in public_module_names():
        module = package if module_name == PACKAGE else package[module_name.removeprefix(f"{PACKAGE}.")]
        runtime = importlib.import_module(module_name)
        for obj in module.members.values():
            if obj.is_alias or obj.name.startswith("_") or not (obj.is_class or obj.is_function):
                continue
            if not _is_documented(obj):
                missing.append(obj.path)
            if not obj.is_class:
                continue
            cls = getattr(runtime, obj.name)
            for method in obj.members.values():
                if method.is_alias or method.name.startswith("_"):
                    continue
                if not (method.is_function or "property" in method.labels):
                    continue
                # an override without its own docstring inherits the base class's (help() shows it)
                if not _is_documented(method) and not inspect.getdoc(getattr(cls, method.name, None)):
                    missing.append(method.path)
    assert not missing, "public names without a docstring:\n" + "\n".join(missing)


def _sections(html: str) -> dict[str, str]:
    """The built CLI page cut into its ``<h2>`` sections, by heading id."""
    parts = re.split(r'(?=<h2 id=")', html)
    found = {}
    for part in parts[1:]:
        match = re.match(r'<h2 id="([^"]+)"', part)
        found[match.group(1)] = part
    return found


def _commands(parser: argparse.ArgumentParser, path: tuple[str, ...] = ()):
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield (*path, name), sub
                yield from _commands(sub, (*path, name))


def test_cli_reference_lists_every_option(site):
    html = _html(site / "cli" / "index.html")
    sections = _sections(html)
    commands = list(_commands(build_parser()))
    assert commands, "the parser has no subcommands"
    missing = []
    for path, parser in commands:
        section = sections.get(path[0])
        if section is None:
            missing.append(f"sb3-r2r {' '.join(path)}: no section")
            continue
        assert f"sb3-r2r {' '.join(path)}" in section
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                continue
            for option in action.option_strings or [action.dest]:
                if f"<code>{option}</code>" not in section:
                    missing.append(f"sb3-r2r {' '.join(path)} {option}")
    assert not missing, "missing from the CLI reference:\n" + "\n".join(missing)


def test_api_reference_covers_every_module(site):
    ids = set()
    for page in (site / "api").rglob("*.html"):
        ids.update(re.findall(r'id="(sb3_rank2reward[\w.]*)"', page.read_text(encoding="utf-8")))
    missing = [name for name in public_module_names() if name not in ids]
    assert not missing, "modules missing from the API reference:\n" + "\n".join(missing)
    # and every documented public class and function of each module has its entry
    absent = []
    for name in public_module_names():
        module = importlib.import_module(name)
        for attr, obj in vars(module).items():
            if attr.startswith("_") or getattr(obj, "__module__", None) != name:
                continue
            if (inspect.isclass(obj) or inspect.isfunction(obj)) and obj.__doc__ and f"{name}.{attr}" not in ids:
                absent.append(f"{name}.{attr}")
    assert not absent, "public objects missing from the API reference:\n" + "\n".join(absent)


def test_few_docstring_examples_are_skipped_and_each_says_why():
    """At most 8 docstring examples skip (they need files, training or a renderer); a comment above each says why."""
    import doctest

    skipped = []
    for name in public_module_names():
        module = importlib.import_module(name)
        for test in doctest.DocTestFinder().find(module, name):
            if test.docstring is None:
                continue
            lines = test.docstring.splitlines()
            for example in test.examples:
                if example.options.get(doctest.SKIP):
                    above = lines[max(0, example.lineno - 3):example.lineno]
                    assert any("skipped:" in line for line in above), f"{test.name}: {example.source.strip()} " \
                        "is skipped without a '# skipped: why' comment above it"
                    skipped.append(f"{test.name}: {example.source.strip()}")
    assert 0 < len(skipped) <= 8, skipped
