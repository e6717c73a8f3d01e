"""Where the benchmark scripts write their numbers into the docs: a block between two markers of a docs page."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

BENCHMARKS_PAGE = Path("docs/benchmarks.md")
FINDINGS_PAGE = Path("docs/findings.md")  # the grid's findings: blocks moved off the benchmarks page are kept there


def write_docs_block(start: str, end: str, block: str, heading: str, page: Path | None = None) -> None:
    """
    Replace what lies between the markers ``start`` and ``end`` of ``page`` with ``block``; where the markers are
    not there yet, append a section titled ``heading`` holding them.

    :param start: the opening marker, e.g. ``<!-- step-cost:start -->``
    :param end: the closing marker
    :param block: the new text between them
    :param heading: a Markdown heading line for a new section
    :param page: the docs page (relative to the repository root, where the scripts are run from); by default the
        benchmarks page, or the findings page where the block lies there
    """
    if page is None:
        page = next((p for p in (BENCHMARKS_PAGE, FINDINGS_PAGE) if p.is_file() and start in p.read_text()),
                    BENCHMARKS_PAGE)
    text = page.read_text()
    marked = f"{start}\n{block}\n{end}"
    if start in text:
        text = text[: text.index(start)] + marked + text[text.index(end) + len(end):]
    else:
        text += f"\n{heading}\n\n{marked}\n"
    page.write_text(text)


def write_result(out: Path, result: dict[str, Any], table: str, start: str, end: str, heading: str) -> None:
    """
    Write a benchmark's result file and print its table, then put the table into the docs page.

    :param out: the result file (JSON; its folder is made)
    :param result: what was measured
    :param table: the Markdown table made from it
    :param start: the docs block's opening marker
    :param end: its closing marker
    :param heading: a heading for the block where the page lacks the markers
    """
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2))
    print(table)
    write_docs_block(start, end, table, heading)
