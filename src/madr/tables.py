"""Markdown tables, the one layout every result's ``to_markdown`` uses."""
from __future__ import annotations

from typing import Iterable, Sequence


def markdown_table(header: Sequence[str], rows: Iterable[Sequence[str]], align: str = "") -> str:
    """``| a | b |`` lines: the header, the alignment row, then each row of cells (text, already formatted).

    ``align`` holds one letter per column, ``l`` (left) or ``r`` (right); columns past its end are left-aligned."""
    if set(align) - {"l", "r"}:
        raise ValueError(f"align must hold only 'l' and 'r', got {align!r}")
    line = lambda cells: "| " + " | ".join(str(c) for c in cells) + " |"
    rule = "|" + "".join("---:|" if align[i:i + 1] == "r" else "---|" for i in range(len(header)))
    return "\n".join([line(header), rule, *(line(r) for r in rows)])
