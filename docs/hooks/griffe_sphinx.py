"""
A griffe extension that makes this package's Sphinx-flavoured docstrings render well with mkdocstrings.

- Cross-reference roles (``:class:`~a.b.C```, ``:func:``, ``:meth:``, ``:data:``, ``:attr:``, ``:mod:``,
  ``:exc:``, ``:obj:``) become autorefs links. Relative names are looked up from the documented object outwards
  (its class, its module, the package), as Sphinx does. A name from outside the package, or of an object the
  docs do not render (no docstring), stays plain code; a relative or package name that resolves nowhere (a
  typo, a renamed object) is logged as a warning, which fails ``mkdocs build --strict``.
- The first paragraph is joined into one line, so that summary tables show the whole first sentence.
- ``Example:`` sections of indented ``>>>`` lines become fenced ``pycon`` blocks (Markdown would otherwise
  run them into the paragraph), without their ``# doctest:`` directives.

Docstrings are only rewritten in memory while the docs build; the source is not touched.
"""

from __future__ import annotations

import logging
import re
import textwrap
from typing import Any

import griffe

logger = logging.getLogger("mkdocs.plugins.sb3_rank2reward.griffe_sphinx")

ROLE = re.compile(r":(?:py:)?(class|func|meth|data|attr|mod|exc|obj|const):`(~?)([\w.]+)(?:\(\))?`")
EXAMPLE_HEADER = re.compile(r"^(Examples?):\s*$")
DOCTEST_DIRECTIVE = re.compile(r"\s*#\s*doctest:.*$")


def _lookup(scope: griffe.Object, dotted: str) -> griffe.Object | griffe.Alias | None:
    found: Any = scope
    for part in dotted.split("."):
        try:
            found = found.members[part]
        except (KeyError, griffe.AliasResolutionError):
            return None
    return found


def resolve(obj: griffe.Object, name: str, collection: griffe.ModulesCollection) -> griffe.Object | None:
    """
    The object a role's target names, seen from ``obj``; ``None`` if there is none in the loaded packages.

    :param obj: the object whose docstring holds the role
    :param name: the role's target, absolute or relative
    :param collection: every loaded module
    """
    scope: Any = obj
    candidates = []
    while scope is not None:
        candidates.append(_lookup(scope, name))
        scope = scope.parent
    top, _, rest = name.partition(".")
    if top in collection.members:
        candidates.append(collection.members[top] if not rest else _lookup(collection.members[top], rest))
    for found in candidates:
        if found is None:
            continue
        try:
            return found.final_target if found.is_alias else found
        except griffe.AliasResolutionError:
            return None  # imported from outside the loaded packages (numpy, torch, ...)
    return None


def _is_rendered(target: griffe.Object) -> bool:
    return target.is_module or bool(target.docstring and target.docstring.value.strip())


def convert_roles(text: str, obj: griffe.Object, collection: griffe.ModulesCollection) -> str:
    """
    Replace Sphinx roles by autorefs links (or plain code where the target is not rendered).

    :param text: a docstring
    :param obj: the object it documents
    :param collection: every loaded module
    """

    def replace(match: re.Match) -> str:
        _, short, name = match.groups()
        shown = name.rsplit(".", 1)[-1] if short else name
        target = resolve(obj, name, collection)
        if target is None:
            package = obj.path.split(".", 1)[0]
            if "." not in name or name.startswith(f"{package}."):  # a typo, or an object renamed or moved
                logger.warning(f"{obj.path}: docstring refers to {name!r}, which does not exist")
            return f"`{shown}`"
        if not _is_rendered(target):
            return f"`{shown}`"
        return f"[`{shown}`][{target.path}]"

    return ROLE.sub(replace, text)


def convert_examples(text: str) -> str:
    """
    Turn ``Example:`` sections (an indented block of ``>>>`` lines and their output) into fenced code blocks.

    :param text: a docstring
    """
    lines = text.split("\n")
    out: list[str] = []
    i = 0
    while i < len(lines):
        match = EXAMPLE_HEADER.match(lines[i])
        if match is None:
            out.append(lines[i])
            i += 1
            continue
        j = i + 1
        block = []
        while j < len(lines) and (lines[j].startswith((" ", "\t")) or (not lines[j].strip() and not block)):
            block.append(lines[j])
            j += 1
        code = textwrap.dedent("\n".join(block)).strip("\n")
        if not code.lstrip().startswith(">>>"):
            out.append(lines[i])  # not a doctest block: leave it
            i += 1
            continue
        code = "\n".join(DOCTEST_DIRECTIVE.sub("", line) for line in code.split("\n"))
        out += [f"**{match.group(1)}:**", "", "```pycon", code, "```", ""]
        i = j
    return "\n".join(out)


def join_first_paragraph(text: str) -> str:
    """
    Join the lines of a docstring's first paragraph (mkdocstrings' summaries show its first line only), unless
    it holds a list, a table, a field or code, where line breaks matter.

    :param text: a docstring
    """
    first, sep, rest = text.partition("\n\n")
    lines = first.split("\n")
    if len(lines) == 1 or any(line.lstrip().startswith(("-", "*", "|", ">>>", ":", "```", "#")) or
                              line.startswith((" ", "\t")) for line in lines):
        return text
    return " ".join(line.strip() for line in lines) + sep + rest


class SphinxRoles(griffe.Extension):
    """Rewrite roles and example sections of every docstring once the package is loaded."""

    def on_package(self, *, pkg: griffe.Module, loader: griffe.GriffeLoader, **kwargs: Any) -> None:
        """
        Walk the loaded package and rewrite its docstrings.

        :param pkg: the package
        :param loader: the loader that loaded it
        """
        seen: set[str] = set()
        stack: list[griffe.Object] = [pkg]
        while stack:
            obj = stack.pop()
            if obj.path in seen:
                continue
            seen.add(obj.path)
            if obj.docstring is not None:
                text = join_first_paragraph(convert_examples(obj.docstring.value))
                obj.docstring.value = convert_roles(text, obj, loader.modules_collection)
            stack.extend(member for member in obj.members.values() if not member.is_alias)
