"""
mkdocs hook: write the CLI reference from the argparse parser at build time.

``docs/cli.md`` holds the marker ``<!-- cli-reference -->``; it is replaced by a section per command of
``sb3_rank2reward.cli.build_parser()`` (nested subcommands too): its help, its usage line and a table per
argument group of every argument with its default and choices. Commands added to the parser appear without
any edit to the docs.
"""

from __future__ import annotations

import argparse
import importlib
import os
from typing import Any

from mkdocs.config.defaults import MkDocsConfig
from mkdocs.exceptions import PluginError
from mkdocs.structure.files import Files
from mkdocs.structure.pages import Page

MARKER = "<!-- cli-reference -->"
PAGE = "cli.md"


def _escape(text: str) -> str:
    """Help text as plain Markdown table text (braces would be read as attribute lists, ``<`` as HTML)."""
    for char, entity in (("|", "\\|"), ("\n", " "), ("{", "&#123;"), ("}", "&#125;"), ("<", "&lt;")):
        text = text.replace(char, entity)
    return text


def _subcommands(parser: argparse.ArgumentParser) -> list[tuple[str, str, argparse.ArgumentParser]]:
    """``(name, help, parser)`` of each subcommand, in the order they were added."""
    found = []
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            helps = {choice.dest: choice.help or "" for choice in action._choices_actions}
            seen: set[int] = set()
            for name, sub in action.choices.items():
                if id(sub) not in seen:  # aliases map to the same parser
                    seen.add(id(sub))
                    found.append((name, helps.get(name, ""), sub))
    return found


def _default(action: argparse.Action) -> str:
    if action.required or action.default in (None, argparse.SUPPRESS) or isinstance(
        action, argparse._StoreTrueAction | argparse._StoreFalseAction | argparse._HelpAction
    ):
        return ""
    default = action.default
    if isinstance(default, list | tuple):
        default = " ".join(str(v) for v in default)
    return f"`{default}`"


def _invocation(parser: argparse.ArgumentParser, action: argparse.Action) -> str:
    """Each option string as its own code span, then the metavar: ``-h``, ``--help``; ``--crop`` ``X Y W H``."""
    formatter = parser._get_formatter()
    if not action.option_strings:
        return f"`{action.dest}`"
    options = ", ".join(f"`{option}`" for option in action.option_strings)
    if action.nargs == 0:
        return options
    return f"{options} `{formatter._format_args(action, action.dest.upper())}`"


def _table(parser: argparse.ArgumentParser, actions: list[argparse.Action]) -> list[str]:
    lines = ["| argument | default | description |", "|---|---|---|"]
    for action in actions:
        if action.help == argparse.SUPPRESS or isinstance(action, argparse._SubParsersAction):
            continue
        text = _escape(action.help or "")
        if action.choices is not None:
            text += (" " if text else "") + "(one of: " + ", ".join(f"`{c}`" for c in action.choices) + ")"
        if action.required and action.option_strings:
            text = "**required.** " + text
        lines.append(f"| {_invocation(parser, action)} | {_default(action)} | {text} |")
    return lines


def command_section(parser: argparse.ArgumentParser, path: list[str], help_text: str, level: int) -> list[str]:
    """
    The Markdown of one command (and, nested, of its subcommands).

    :param parser: the command's parser
    :param path: the words that invoke it, e.g. ``["sb3-r2r", "fit-ranker"]``
    :param help_text: its one-line help from the parent parser
    :param level: heading level
    """
    anchor = "-".join(path[1:]) or "sb3-r2r"
    lines = [f"{'#' * level} `{' '.join(path)}` {{#{anchor}}}", ""]
    if help_text:
        lines += [_escape(help_text[0].upper() + help_text[1:] + ("" if help_text.endswith(".") else ".")), ""]
    if parser.description and parser.description != help_text:
        lines += [_escape(parser.description), ""]
    usage = parser.format_usage().strip().removeprefix("usage: ")
    lines += ["```text", usage, "```", ""]
    for group in parser._action_groups:
        actions = [a for a in group._group_actions if not isinstance(a, argparse._SubParsersAction)]
        if not actions:
            continue
        title = group.title or "arguments"
        lines += [f"**{title[0].upper() + title[1:]}**", ""]
        if group.description:
            lines += [_escape(group.description), ""]
        lines += [*_table(parser, actions), ""]
    for name, sub_help, sub in _subcommands(parser):
        lines += command_section(sub, [*path, name], sub_help, min(level + 1, 6))
    return lines


def reference(parser: argparse.ArgumentParser) -> str:
    """
    The whole reference: a summary table of the commands, then a section per command.

    :param parser: the top-level parser
    """
    commands = _subcommands(parser)
    lines = ["| command | what it does |", "|---|---|"]
    lines += [f"| [`{parser.prog} {name}`](#{name}) | {_escape(help_text)} |" for name, help_text, _ in commands]
    lines.append("")
    for name, help_text, sub in commands:
        lines += command_section(sub, [parser.prog, name], help_text, 2)
    return "\n".join(lines)


def on_page_markdown(markdown: str, page: Page, config: MkDocsConfig, files: Files, **kwargs: Any) -> str:
    """Put the generated reference where the CLI page has its marker."""
    if page.file.src_uri != PAGE:
        return markdown
    if MARKER not in markdown:
        raise PluginError(f"docs/{PAGE} must contain {MARKER}, where the generated CLI reference goes")
    import sb3_rank2reward.cli

    cli = importlib.reload(sb3_rank2reward.cli)  # under `mkdocs serve`, pick up commands added since the start
    columns = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = "100"  # argparse wraps usage lines to the terminal: make the page the same everywhere
    try:
        return markdown.replace(MARKER, reference(cli.build_parser()))
    finally:
        if columns is None:
            del os.environ["COLUMNS"]
        else:
            os.environ["COLUMNS"] = columns
