"""``NAME=ITEM[,ITEM...]``: a named group of held-out folders or reports on a command line (the
comparisons that choose a setting over several held-out looks at once)."""

from __future__ import annotations


def parse_group(text: str, item: str = "ITEM") -> tuple[str, list[str]]:
    """(NAME, items) of ``NAME=A,B,...``; ValueError naming the expected form (``item`` names what
    the items are, e.g. REPORT or DIR[:SPLIT]).

        >>> parse_group("B=data/valB2048,data/valB2048b")
        ('B', ['data/valB2048', 'data/valB2048b'])
    """
    name, sep, rest = text.partition("=")
    items = [x for x in rest.split(",") if x]
    if not sep or not name or not items:
        raise ValueError(f"expected NAME={item}[,{item}...], got {text!r}")
    return name, items
