"""Counterbalancing: the order in which each participant meets the conditions.

A balanced Latin square (Williams design) of n conditions: every condition appears in every
position equally often, and every condition follows every other one immediately equally often,
so neither a position effect nor a carry-over from the previous condition favours any of them.
For even n that takes n rows; for odd n, n rows and their n mirror images (2n rows).
Participant k (in the order they enrolled) takes row k mod the number of rows.
"""

from __future__ import annotations

import random
from collections.abc import Sequence

METHODS = ("balanced-latin-square", "random", "fixed")


def balanced_latin_square(n: int) -> list[list[int]]:
    """The rows of a balanced Latin square over 0..n-1 (n >= 1)."""
    if n < 1:
        raise ValueError("a Latin square needs at least one condition")
    # First row 0, 1, n-1, 2, n-2, ...; row i adds i to every entry (mod n).
    first: list[int] = []
    low, high = 0, n - 1
    for index in range(n):
        if index % 2 == 0:
            first.append(low if index == 0 else high)
            if index:
                high -= 1
        else:
            low += 1
            first.append(low)
    rows = [[(value + shift) % n for value in first] for shift in range(n)]
    if n % 2 == 1 and n > 1:
        rows += [list(reversed(row)) for row in rows]
    return rows


def condition_order(conditions: Sequence[str], method: str, participant_index: int, seed: int = 0) -> list[str]:
    """The conditions in the order participant number `participant_index` (from 0) meets them."""
    if method == "balanced-latin-square":
        rows = balanced_latin_square(len(conditions))
        return [conditions[i] for i in rows[participant_index % len(rows)]]
    if method == "random":
        order = list(conditions)
        random.Random(f"{seed}:{participant_index}").shuffle(order)
        return order
    if method == "fixed":
        return list(conditions)
    raise ValueError(f"unknown counterbalancing {method!r}")
