"""Shell commands written in the docs, read back so that tests run them as a user would (at smaller budgets)."""

from __future__ import annotations

import re
import shlex


def commands_in_block(text: str, name: str) -> list[list[str]]:
    """
    The commands between ``<!-- NAME:start -->`` and ``<!-- NAME:end -->``: comments dropped, lines ending in a
    backslash joined to the next, code fences skipped; each command split as the shell would.

    :param text: the page
    :param name: the block's marker name
    """
    block = re.search(rf"<!-- {name}:start -->(.*?)<!-- {name}:end -->", text, re.S)
    assert block, f"the page lost its {name} block"
    commands, pending = [], ""
    for line in block.group(1).splitlines():
        line = line.split("#")[0].strip()
        if line.endswith("\\"):  # a command continued on the next line
            pending += line[:-1] + " "
        elif line and not line.startswith("```"):
            commands.append(shlex.split(pending + line))
            pending = ""
    return commands


def with_values(args: list[str], values: dict[str, str | dict[str, str]], command: str) -> list[str]:
    """
    ``args`` with the value after each option of ``values`` replaced: by ``values[option]``, or by
    ``values[option][command]`` where the value depends on the command.

    :param args: the command line
    :param values: option -> new value (or command -> new value)
    :param command: the subcommand, e.g. ``"fit-ranker"``
    """
    args = list(args)
    for i, arg in enumerate(args[:-1]):
        if arg in values:
            value = values[arg]
            args[i + 1] = value[command] if isinstance(value, dict) else value
    return args
