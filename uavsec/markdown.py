"""Markdown tables as uavsec's reports print them (bench, latch, critic fit): a base module, no uavsec imports."""
from __future__ import annotations

from typing import Iterable


def table_row(cells: Iterable[object]) -> str:
    """``| a | b | c |``."""
    return "| " + " | ".join(str(c) for c in cells) + " |"


def table_head(heads: list[str]) -> list[str]:
    """The header row and its ``|---|`` rule."""
    return [table_row(heads), "|" + "---|" * len(heads)]
