"""Where the benchmark scripts write their numbers into the docs: a block between two markers of a docs page."""

from __future__ import annotations

from pathlib import Path

BENCHMARKS_PAGE = Path("docs/benchmarks.md")


def write_docs_block(start: str, end: str, block: str, heading: str, page: Path = BENCHMARKS_PAGE) -> None:
    """
    Replace what lies between the markers ``start`` and ``end`` of ``page`` with ``block``; where the markers are
    not there yet, append a section titled ``heading`` holding them.

    :param start: the opening marker, e.g. ``<!-- step-cost:start -->``
    :param end: the closing marker
    :param block: the new text between them
    :param heading: a Markdown heading line for a new section
    :param page: the docs page (relative to the repository root, where the scripts are run from)
    """
    text = page.read_text()
    marked = f"{start}\n{block}\n{end}"
    if start in text:
        text = text[: text.index(start)] + marked + text[text.index(end) + len(end):]
    else:
        text += f"\n{heading}\n\n{marked}\n"
    page.write_text(text)
