"""Region algebra: `region wet = kitchen or bathroom`, `region dry_hall = hallway and not wet`.

The checker resolves every `region NAME = EXPR` into a label mask like any other region, so
nothing after it knows a region was built from others. These helpers do the set part, on
bool masks of any shape (a grid's `(rows, cols)` cells, a gym world's states): `names` lists
the labels an expression uses (each with its span, for "unknown label" errors),
`definition_order` sorts the definitions so each comes after the regions it uses (or names a
cycle), `evaluate` computes one mask. `not X` is the complement over the whole world: every
cell that is not in X (obstacles included; entering one is a crash whatever the rule).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping, Sequence

import numpy as np

from shieldlang.lang.syntax import RegionAlgebra, RegionAnd, RegionExpr, RegionName, RegionNot, RegionOr


def names(expr: RegionExpr) -> Iterator[RegionName]:
    """Every label the expression uses, left to right (repeats kept: each has its own span)."""
    if isinstance(expr, RegionName):
        yield expr
    elif isinstance(expr, RegionNot):
        yield from names(expr.operand)
    elif isinstance(expr, (RegionAnd, RegionOr)):
        yield from names(expr.left)
        yield from names(expr.right)
    else:
        raise TypeError(f"not a region expression: {expr!r}")


def evaluate(expr: RegionExpr, lookup: Callable[[str], np.ndarray] | Mapping[str, np.ndarray]) -> np.ndarray:
    """bool mask of `expr`, each name's mask from `lookup` (a mapping or a function; all masks
    the same shape). A fresh array: the operands are never modified."""
    get = lookup.__getitem__ if isinstance(lookup, Mapping) else lookup
    if isinstance(expr, RegionName):
        return np.array(get(expr.name), dtype=bool, copy=True)
    if isinstance(expr, RegionNot):
        return ~evaluate(expr.operand, get)
    if isinstance(expr, RegionAnd):
        return evaluate(expr.left, get) & evaluate(expr.right, get)
    if isinstance(expr, RegionOr):
        return evaluate(expr.left, get) | evaluate(expr.right, get)
    raise TypeError(f"not a region expression: {expr!r}")


def definition_order(definitions: Sequence[RegionAlgebra]) -> tuple[list[RegionAlgebra], list[RegionAlgebra] | None]:
    """The definitions ordered so each follows those it uses, and None; or, when some
    definitions use each other in a circle, the ones ordered so far and that circle, ending
    where it started (`a = b or c`, `b = a`: the definitions of a, b, a)."""
    by_name = {d.name: d for d in definitions}
    ordered: list[RegionAlgebra] = []
    done: set[str] = set()
    for definition in definitions:
        cycle = _visit(definition, by_name, done, ordered, [])
        if cycle is not None:
            return ordered, cycle
    return ordered, None


def _visit(
    definition: RegionAlgebra,
    by_name: Mapping[str, RegionAlgebra],
    done: set[str],
    ordered: list[RegionAlgebra],
    stack: list[RegionAlgebra],
) -> list[RegionAlgebra] | None:
    """Depth first: the definitions `definition` uses go first (definitions are few and short)."""
    if definition.name in done:
        return None
    on_stack = [d.name for d in stack]
    if definition.name in on_stack:
        return stack[on_stack.index(definition.name) :] + [definition]
    stack.append(definition)
    for used in names(definition.expr):
        inner = by_name.get(used.name)
        if inner is not None:
            cycle = _visit(inner, by_name, done, ordered, stack)
            if cycle is not None:
                return cycle
    stack.pop()
    done.add(definition.name)
    ordered.append(definition)
    return None


def resolve(definitions: Sequence[RegionAlgebra], labels: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The mask of every definition over `labels` (which must hold every other name used):
    the definitions in `definition_order`; ValueError on a cycle (the checker reports those
    with their spans before calling this)."""
    ordered, cycle = definition_order(definitions)
    if cycle is not None:
        raise ValueError("regions defined in a circle: " + " -> ".join(d.name for d in cycle))
    known = dict(labels)
    result: dict[str, np.ndarray] = {}
    for definition in ordered:
        mask = evaluate(definition.expr, known)
        known[definition.name] = mask
        result[definition.name] = mask
    return result
