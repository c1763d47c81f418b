"""Checking a `world minigrid` block: the id, the options, the labels' object types.

The checker (`lang.checker`) calls `check_minigrid_world` and gets the block's label names and
its diagnostics. Everything MiniGrid-specific is grounded in MiniGrid itself, imported only
here and only when a spec has such a block: the registry (unknown ids get a did-you-mean among
MiniGrid's ids; an id of another kind of environment is refused), the constructor's signature
(options typed from it; `seed` is the reset seed), `OBJECT_TO_IDX` (the object types a label
may name) and the reset layout (an environment or layout shieldlang cannot model exactly is
refused here, not at compile time). `module:Class` ids are refused unless the caller allows
imports, as for `world gym`.
"""

from __future__ import annotations

from collections.abc import Callable

from shieldlang.errors import DataError, Diagnostic, diagnostic_at, did_you_mean
from shieldlang.lang.codes import register
from shieldlang.lang.syntax import GymOption, MinigridWorld, ObjectLabel, RegionAlgebra, Span

#: The ways a label reads the state: the agent's cell, the cell in front of it, its hand.
LABEL_KINDS = ("tile", "facing", "carrying")

#: The labels every MiniGrid world has (`obstacle` is the lava; a spec's own label of the same
#: name replaces them).
BUILTIN_LABELS = ("goal", "lava", "obstacle")

#: What the agent can stand on: a `tile` label of another type labels no state.
_STANDABLE = ("floor", "lava", "goal", "door")
#: What the agent can carry.
_CARRIABLE = ("key", "ball", "box")


def check_minigrid_world(
    world: MinigridWorld,
    source: str,
    filename: str,
    *,
    allow_import: bool = False,
    max_states: int | None = None,
) -> tuple[frozenset[str], list[Diagnostic]]:
    """The block's label names (its own and the built-ins) and every problem with it, the
    layout's reachable states counted against `max_states` (default: the MiniGrid limit)."""
    diagnostics: list[Diagnostic] = []

    def error(code: str, span: Span, message: str, hint: str | None = None) -> None:
        diagnostics.append(diagnostic_at(source, filename, span, message, hint, code=register(code)))

    names: set[str] = set(BUILTIN_LABELS)
    seen: dict[str, Span] = {}
    for item in world.items:
        if isinstance(item, RegionAlgebra):
            names.add(item.name)
            continue
        key = ("option " if isinstance(item, GymOption) else "label ") + item.name
        if key in seen:
            error("gym-item-twice", item.name_span, f"`{key}` is given twice", f"the first is at line {seen[key].line}")
        seen[key] = item.span
        if isinstance(item, ObjectLabel):
            names.add(item.name)
    id_span = world.id_span if world.id_span != Span() else world.span

    try:
        from shieldlang.worlds.minigrid import import_minigrid

        import_minigrid()
    except DataError as exc:
        error("minigrid-world", id_span, exc.message, exc.hint)
        return frozenset(names), diagnostics

    from minigrid.core.constants import OBJECT_TO_IDX

    for item in world.items:
        if isinstance(item, ObjectLabel):
            _check_label(item, OBJECT_TO_IDX, error)

    from shieldlang.worlds.minigrid import (
        DEFAULT_MAX_STATES,
        MinigridWorldError,
        enumerate_states,
        resolve,
        spec_layout,
        typed_options,
        unsupported_step,
    )

    try:
        target = resolve(world, allow_import)
    except MinigridWorldError as exc:
        error("minigrid-world", id_span, exc.message, exc.hint)
        return frozenset(names), diagnostics
    _, _, problems = typed_options(world, target)
    for span, message, hint in problems:
        error("minigrid-option", span, message, hint)
    if problems:
        return frozenset(names), diagnostics
    why = unsupported_step(target.creator)
    if why is not None:
        error("minigrid-world", id_span, why, "shieldlang shields MiniGrid worlds whose step is MiniGrid's own (docs/minigrid.md)")
        return frozenset(names), diagnostics
    try:
        layout, _, _, _ = spec_layout(world, allow_import)
        enumerate_states(layout, DEFAULT_MAX_STATES if max_states is None else max_states)  # cached for the compiler
    except MinigridWorldError as exc:
        error("minigrid-world", id_span, exc.message, exc.hint)
    return frozenset(names), diagnostics


_Report = Callable[[str, Span, str, "str | None"], None]


def _check_label(item: ObjectLabel, object_to_idx: dict[str, int], report: _Report) -> None:
    span = item.type_span if item.type_span != Span() else item.span
    if item.kind not in LABEL_KINDS:
        report("minigrid-label", item.span, f"a MiniGrid label is `tile`, `facing` or `carrying`, not `{item.kind}`", None)
        return
    known = [t for t in object_to_idx if t not in ("unseen", "empty", "agent")]
    if item.object_type not in known:
        hint = did_you_mean(item.object_type, known, known="MiniGrid's object types")
        report("minigrid-label", span, f'MiniGrid has no object type "{item.object_type}"', hint)
        return
    if item.kind == "tile" and item.object_type not in _STANDABLE:
        report(
            "minigrid-label",
            span,
            f'the agent never stands on a {item.object_type}, so `tile "{item.object_type}"` labels nothing',
            f'use `facing "{item.object_type}"`: the states in which the agent faces one',
        )
    elif item.kind == "carrying" and item.object_type not in _CARRIABLE:
        report(
            "minigrid-label",
            span,
            f'the agent cannot carry a {item.object_type}, so `carrying "{item.object_type}"` labels nothing',
            "it can carry keys, balls and boxes",
        )
