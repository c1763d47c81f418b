"""Vectorised text: many lines of a model file built as byte matrices, joined once.

A model file of a 1000 x 1000 grid has millions of lines, too many to format one at a time in
Python. Each field of a line is a `uint8` matrix, one row per line, padded with NUL bytes
(which never occur in the text): integers by digit arithmetic, repeated words (action names,
probabilities, label sets) by looking up a small table of distinct strings. Fields are placed
side by side, the NULs dropped, and the bytes written in one go.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

Field = np.ndarray  # uint8 [n, width], NUL-padded


def const(text: str, n: int) -> Field:
    """The same text on each of `n` lines."""
    row = np.frombuffer(text.encode("utf-8"), dtype=np.uint8)
    return np.broadcast_to(row, (n, row.size))


#: "0000".."9999" as bytes: integers are formatted four digits per table look-up.
_FOUR_DIGITS = np.array([list(f"{i:04d}".encode()) for i in range(10_000)], dtype=np.uint8)


def ints(values: np.ndarray) -> Field:
    """Non-negative integers in decimal (no padding left once the NULs are dropped)."""
    values = np.asarray(values, dtype=np.int64).reshape(-1)
    if values.size and values.min() < 0:
        raise ValueError("ints() formats non-negative integers only")
    top = int(values.max()) if values.size else 0
    width = len(str(top))
    groups = -(-width // 4)
    out = np.empty((values.size, groups * 4), dtype=np.uint8)
    rest = values
    for group in range(groups - 1, -1, -1):
        rest, low = np.divmod(rest, 10_000)
        out[:, group * 4 : group * 4 + 4] = _FOUR_DIGITS[low]
    # Leading zeros (all but the last digit) become padding.
    powers = 10 ** np.arange(groups * 4 - 1, 0, -1, dtype=np.int64)
    out[:, :-1][values[:, None] < powers] = 0
    return out[:, groups * 4 - width :]


def signed(values: np.ndarray) -> Field:
    """Integers in decimal, negative ones with a `-` (a PRISM variable may range below 0)."""
    values = np.asarray(values, dtype=np.int64).reshape(-1)
    if not values.size or values.min() >= 0:
        return ints(values)
    return line(blank(const("-", values.size), values < 0), ints(np.abs(values)))


def words(table: Sequence[str], index: np.ndarray) -> Field:
    """`table[index]` for each line: few distinct strings, many lines."""
    encoded = [text.encode("utf-8") for text in table]
    width = max((len(b) for b in encoded), default=0)
    matrix = np.zeros((len(encoded), max(width, 1)), dtype=np.uint8)
    for row, text in enumerate(encoded):
        matrix[row, : len(text)] = np.frombuffer(text, dtype=np.uint8)
    return matrix[np.asarray(index, dtype=np.intp).reshape(-1)]


def numbers(values: np.ndarray) -> Field:
    """Floats in Python's shortest round-trip form (`0.3333333333333333`, `1`, `-10`), one
    table entry per distinct value."""
    values = np.asarray(values, dtype=np.float64).reshape(-1)
    distinct, inverse = _distinct(values)
    return words([number_text(float(v)) for v in distinct], inverse)


def _distinct(values: np.ndarray, few: int = 16) -> tuple[np.ndarray, np.ndarray]:
    """`np.unique(values, return_inverse=True)`, without its sort when there are only a few
    distinct values (probabilities and rewards usually): one pass per value."""
    inverse = np.full(values.size, -1, dtype=np.intp)
    found: list[float] = []
    remaining = values
    where = np.arange(values.size)
    while remaining.size and len(found) < few:
        value = remaining[0]
        hit = remaining == value
        inverse[where[hit]] = len(found)
        found.append(float(value))
        remaining, where = remaining[~hit], where[~hit]
    if remaining.size:
        return np.unique(values, return_inverse=True)
    return np.asarray(found), inverse


def number_text(value: float) -> str:
    """`1` rather than `1.0`, else the shortest repr that reads back as the same float."""
    if value == int(value) and abs(value) < 1e15:
        return str(int(value))
    return repr(value)


def line(*fields: Field) -> Field:
    """Fields side by side (all with the same number of lines)."""
    return np.concatenate([np.asarray(f, dtype=np.uint8) for f in fields], axis=1)


def blank(field: Field, keep: np.ndarray) -> Field:
    """The lines where `keep` is False emptied (all NUL): slots that do not exist."""
    out = np.array(field, dtype=np.uint8, copy=True)
    out[~np.asarray(keep, dtype=bool).reshape(-1)] = 0
    return out


def text(field: Field) -> bytes:
    """The bytes of all lines, in order, NULs dropped."""
    flat = np.ascontiguousarray(field).reshape(-1)
    return flat[flat != 0].tobytes()


Part = str | np.ndarray


def width(parts: Sequence[Part]) -> int:
    """How many bytes wide `parts` are side by side."""
    return sum(len(p.encode("utf-8")) if isinstance(p, str) else int(p.shape[-1]) for p in parts)


def fill(target: np.ndarray, parts: Sequence[Part]) -> None:
    """Write `parts` side by side into `target` (uint8 [..., width(parts)]), in place: texts
    broadcast to every line, fields reshaped to the target's leading shape. No copies of the
    whole line are made, which is what joining fields one by one would cost."""
    lead = target.shape[:-1]
    column = 0
    for part in parts:
        if isinstance(part, str):
            data = np.frombuffer(part.encode("utf-8"), dtype=np.uint8)
        else:
            data = part.reshape(*lead, part.shape[-1])
        size = int(data.shape[-1])
        target[..., column : column + size] = data
        column += size


def split(view: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """`view` reshaped without a copy (an error if it cannot be), so writes reach the original."""
    out = view.view()
    out.shape = shape
    return out
