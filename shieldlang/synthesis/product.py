"""The product of a world and its monitors: the world model a shield with history is built on.

docs/compiling.md, "Rules over time: the product". A product state is a pair `(s, m)` of a world
state and a joint monitor state (`synthesis/monitors.py`); the product holds the pairs that runs
reach from *every* world state with its initial monitor (so a run may start anywhere, as
`make_env`'s reset options allow), and its transitions pair each world transition with the
monitor's update: `(s, m) -a-> (s', update[m, letter[s'], a])`. A terminal world state ends the
run, so its product states loop on themselves (the monitor reads no position past the end).

Product states are numbered in the order a breadth-first search meets them, the initial pairs
first: product state `s < S` is world state `s` with its initial monitor, so a world start is
also its product start. Everything is whole-array numpy, a frontier at a time: each product
state is expanded once, never a Python loop per product state.

`build_product(spec, world)` is the interface for the rest of shieldlang (the compiler, the
environments: `make_env` simulates a product run with `Product.world`'s rewards, which pay a
`once` reward only on the first entry).
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, cast

import numpy as np

from shieldlang.errors import SpecError, diagnostic_at
from shieldlang.lang.limits import DEFAULT_MAX_STATES
from shieldlang.lang.spec import GridLayout, Spec
from shieldlang.lang.syntax import NeverComeWithin
from shieldlang.synthesis.monitors import JointMonitor, is_temporal, spec_monitor
from shieldlang.tables.product_map import ProductMap
from shieldlang.worlds.model import LazyReward, WorldModel

#: The dense index `[S, M]` may have at most this many entries per allowed product state
#: (4 bytes each): with the default limit, 32 million entries, 128 MB.
INDEX_FACTOR = 8

#: Product states expanded per block when the transitions are written (bounds temporaries).
BLOCK = 1 << 20


class ProductSizeError(Exception):
    """The product would pass a size limit (turned into a SpecError by `build_product`)."""

    def __init__(self, message: str, hint: str) -> None:
        super().__init__(message)
        self.message = message
        self.hint = hint


@dataclass(frozen=True, eq=False)
class Product:
    """A world paired with its monitors.

    world    the product world model: states `(s, m)`, labels, rewards, terminal states lifted,
             `cell_of` the robot's cell, rewards of `once` labels paid only on the first entry
    map      the `ProductMap` stored with the tables (what a runtime needs to follow a run)
    monitor  the joint monitor
    base     the world itself
    """

    world: WorldModel
    map: ProductMap
    monitor: JointMonitor
    base: WorldModel

    @property
    def n_states(self) -> int:
        return self.world.n_states

    def __iter__(self) -> Iterator[Any]:
        """`world, product_map = product_world(...)` unpacks as a pair."""
        return iter((self.world, self.map))

    def rule_bad(self, rule: int) -> np.ndarray:
        """bool [S']: product states at which safety rule `rule` (a rule over time) is broken."""
        return self.monitor.rule_flag(rule)[self.map.monitor_state]

    def visited(self, label: str) -> np.ndarray:
        """bool [S']: product states whose history has visited `label` (positions 0..t)."""
        return self.monitor.visited(label)[self.map.monitor_state]

    def lift(self, per_world_state: np.ndarray) -> np.ndarray:
        """A world-state array (first axis S) read at each product state's world state."""
        return np.asarray(per_world_state)[self.map.world_state]

    @property
    def rules(self) -> ProductRules:
        """What `compile_safety` asks of the product (its `history`)."""
        return ProductRules(self)


class ProductRules:
    """The safety rules a product decides itself: the rules over time (by the monitor's
    flags) and the rules that need the world's geometry (`never come within`: computed on the
    world, read at each product state's cell). Every other rule reads the lifted labels,
    bumps and transitions of the product world directly."""

    def __init__(self, product: Product) -> None:
        self.product = product

    def handles(self, rule: object) -> bool:
        return is_temporal(rule) or isinstance(rule, NeverComeWithin)

    def bad_states(self, index: int, rule: object, ctx: Any) -> np.ndarray:
        if is_temporal(rule):
            return self.product.rule_bad(index)
        from shieldlang.synthesis.safety import bad_states

        return self.product.lift(bad_states(self.product.base, rule, ctx))  # type: ignore[arg-type]


def build_product(spec: Spec, world: WorldModel, *, max_states: int | None = None) -> Product | None:
    """The product of `spec`'s monitors with `world`; None when the spec needs no history
    (no rule over time, no `until/after visiting`, no `once` reward).

    `max_states` (default: the spec's own limit, else `DEFAULT_MAX_STATES`) bounds the product's
    states; past it, or when the dense index would not fit, a SpecError at the first rule over
    time names the size it would need, with the `--max-states` hint."""
    limit = max_states if max_states is not None else spec.max_states
    monitor = spec_monitor(spec, world.state_labels, world.n_states, world.action_names, world.regions)
    if monitor is None:
        return None
    once: list[tuple[str, float]] = []
    if isinstance(spec.world, GridLayout):
        once = [(label, float(spec.world.rewards.get(label, 0.0))) for label in sorted(spec.world.once_rewards)]
    try:
        return product_world(world, monitor, max_states=limit, once=once)
    except ProductSizeError as too_big:
        rules = [r for r in (*spec.temporal_rules, *spec.safety_rules) if r.span.line]
        span = rules[0].span if rules else spec.tree.span
        raise SpecError(diagnostic_at(spec.source, spec.filename, span, too_big.message, too_big.hint)) from None


def product_world(
    world: WorldModel,
    monitor: JointMonitor,
    *,
    max_states: int = DEFAULT_MAX_STATES,
    once: Sequence[tuple[str, float]] = (),
) -> Product:
    """The reachable product of `world` and `monitor` (see the module docstring). `once`: the
    labels whose reward (included in the world's reward of every move into them) is paid only
    on the first entry; the monitor tracks their visits."""
    n_world, n_monitor = world.n_states, monitor.n_states
    n_actions, n_succ = world.n_actions, world.n_successors
    if n_world * n_monitor > INDEX_FACTOR * max_states:
        raise ProductSizeError(
            f"the product of the world ({n_world:,} states) and the rules' monitors ({n_monitor:,} states) "
            f"would need an index of {n_world * n_monitor:,} pairs, more than {INDEX_FACTOR} x the limit of {max_states:,}",
            f"raise the limit with `--max-states {-(-n_world * n_monitor // INDEX_FACTOR)}`, or use smaller bounds",
        )
    small = n_world * n_monitor < 2**31 and update_entries(monitor) < 2**31
    dtype = np.int32 if small else np.int64
    letter: np.ndarray = np.asarray(monitor.letters.letter, dtype=dtype)
    terminal = np.asarray(world.terminal, dtype=bool)
    possible = np.asarray(world.probability > 0)
    search = _Search(np.asarray(world.next_state), possible, terminal, letter, np.asarray(monitor.update), dtype)

    index = np.full(n_world * n_monitor, -1, dtype=dtype)
    first_monitor: np.ndarray = np.asarray(monitor.initial, dtype=dtype)[letter]
    world_parts: list[np.ndarray] = [np.arange(n_world, dtype=dtype)]
    monitor_parts = [first_monitor]
    index[world_parts[0] * n_monitor + first_monitor] = np.arange(n_world, dtype=dtype)
    count = n_world
    # Each level's successor codes [F, A, K], kept: after the search they are the product's
    # transitions, one gather through the index (nothing is computed twice).
    successor_parts: list[np.ndarray] = []
    frontier_world, frontier_monitor = world_parts[0], first_monitor
    while frontier_world.size:
        successors = search.successors(frontier_world, frontier_monitor)
        successor_parts.append(successors)
        codes = search.fresh(successors, frontier_world, index)
        if codes.size == 0:
            break
        if count + codes.size > max_states or count > max_states:
            total = search.count_all(index, codes, count)
            raise ProductSizeError(
                f"the product of the world ({n_world:,} states) and the rules' monitors ({n_monitor:,} states) "
                f"has {total:,} states, more than the limit of {max_states:,}",
                f"raise the limit with `--max-states {total}` (the tables need about {_bytes(total * (8 * n_actions + 24))}), "
                "or use smaller bounds",
            )
        index[codes] = np.arange(count, count + codes.size, dtype=dtype)
        count += codes.size
        frontier_world, frontier_monitor = np.divmod(codes, n_monitor)
        world_parts.append(frontier_world)
        monitor_parts.append(frontier_monitor)

    world_state = np.concatenate(world_parts).astype(np.int32, copy=False)
    monitor_state = np.concatenate(monitor_parts).astype(np.int32, copy=False)
    product_next = np.empty((count, n_actions, n_succ), dtype=np.int32)
    low = 0
    for successors in successor_parts:
        high = low + successors.shape[0]
        ws = world_state[low:high]
        stays = (
            ~possible[ws] | terminal[ws][:, None, None]
            if not search.certain
            else np.broadcast_to(terminal[ws][:, None, None], successors.shape)
        )
        product_next[low:high] = np.where(stays, np.arange(low, high, dtype=np.int32)[:, None, None], index[successors])
        low = high
    del successor_parts

    pmap = ProductMap(
        world_state=world_state,
        monitor_state=monitor_state,
        letter=letter.astype(np.int32, copy=False),
        update=np.asarray(monitor.update, dtype=np.int32),
        initial=np.asarray(monitor.initial, dtype=np.int32),
        index=index.reshape(n_world, n_monitor).astype(np.int32, copy=False),
        violated=np.asarray(monitor.violated, dtype=np.int16),
        monitor_names=monitor.names,
    )
    lifted = _lift_world(world, pmap, monitor, product_next, once)
    return Product(world=lifted, map=pmap, monitor=monitor, base=world)


def update_entries(monitor: JointMonitor) -> int:
    return int(np.prod(monitor.update.shape))


class _Search:
    """One frontier of the product's breadth-first search: the successors of a batch of
    product states as codes `s' * M + m'`, and those not yet in the index, each once. The
    index itself is the scratch that drops repeats (no sort); int32 arithmetic where the codes
    fit (half the memory traffic: the search is bound by it)."""

    def __init__(
        self, next_state: np.ndarray, possible: np.ndarray, terminal: np.ndarray, letter: np.ndarray, update: np.ndarray, dtype: type
    ) -> None:
        self.next_state: np.ndarray = np.asarray(next_state, dtype=dtype)
        self.certain = bool(possible.all())
        self.possible = possible
        self.terminal = terminal
        self.letter = letter
        n_monitor, n_letters, n_actions = update.shape
        self.n_monitor = n_monitor
        self.update: np.ndarray = np.asarray(update, dtype=dtype).reshape(-1)
        self.stride = n_letters * n_actions
        self.n_actions = n_actions
        self.action: np.ndarray = np.arange(n_actions, dtype=dtype)[None, :, None]

    def successors(self, world: np.ndarray, monitor: np.ndarray) -> np.ndarray:
        """Codes [F, A, K] of every slot of every state in the batch (terminal ones too: the
        caller keeps them out of the search and makes them loops)."""
        succ = self.next_state[world]
        slot = (monitor * self.stride)[:, None, None] + self.letter[succ] * self.n_actions + self.action
        return succ * self.n_monitor + self.update[slot]

    def fresh(self, successors: np.ndarray, world: np.ndarray, index: np.ndarray) -> np.ndarray:
        """The codes of `successors` (of non-terminal states, possible slots) not yet in the
        index, without repeats."""
        moving = ~self.terminal[world]
        if self.certain:
            codes = successors[moving].reshape(-1) if not moving.all() else successors.reshape(-1)
        else:
            codes = successors[self.possible[world] & moving[:, None, None]]
        codes = codes[index[codes] < 0]
        if codes.size < 2:
            return codes
        mark = -2 - np.arange(codes.size, dtype=index.dtype)
        index[codes] = mark
        codes = codes[index[codes] == mark]
        index[codes] = -1
        return codes

    def count_all(self, index: np.ndarray, codes: np.ndarray, count: int) -> int:
        """How many states the product would have: the search goes on marking the index
        (already allocated, bounded) without building anything else, so the message names
        the real size."""
        while codes.size:
            index[codes] = 0
            count += codes.size
            world, monitor = np.divmod(codes, self.n_monitor)
            codes = self.fresh(self.successors(world, monitor), world, index)
        return count


def _bytes(n: int) -> str:
    for unit in ("bytes", "KB", "MB", "GB", "TB"):
        if n < 1024 or unit == "TB":
            return f"{n:.0f} {unit}" if unit == "bytes" else f"{n:.1f} {unit}"
        n /= 1024  # type: ignore[assignment]
    return f"{n} bytes"


def _lift_world(
    world: WorldModel, pmap: ProductMap, monitor: JointMonitor, product_next: np.ndarray, once: Sequence[tuple[str, float]]
) -> WorldModel:
    """The product's world model: every per-state array of the world read at each product
    state's world state; the probabilities a broadcast again where the world's are."""
    ws = pmap.world_state
    count = pmap.n_states
    probability = np.asarray(world.probability)
    if probability.ndim == 3 and probability.strides == (0, 0, 0):
        product_probability = np.broadcast_to(probability.reshape(-1)[0], (count, *probability.shape[1:]))
    else:
        product_probability = probability[ws]
    labels = Lifted(world.state_labels, ws)
    transition_labels = Lifted(world.transition_labels, ws)

    def reward() -> np.ndarray:
        base = np.asarray(world.reward)[ws]
        if not once:
            return base
        base = base.copy()
        for label, value in once:
            # Paid on the first entry only: a move into the label from a history that has
            # visited it already gets the label's reward taken back.
            seen = monitor.visited(label)[pmap.monitor_state]
            into = np.asarray(world.state_labels[label], dtype=bool)[world.next_state[ws]]
            base -= np.where(seen[:, None, None] & into & ~np.asarray(world.terminal, dtype=bool)[ws][:, None, None], value, 0.0)
        return base

    return WorldModel(
        next_state=product_next,
        probability=product_probability,
        reward=cast(np.ndarray, LazyReward(reward)),
        terminal=np.asarray(world.terminal, dtype=bool)[ws],
        start=np.asarray(world.start, dtype=np.int64).copy(),
        action_names=world.action_names,
        state_labels=labels,
        transition_labels=transition_labels,
        bump=None if world.bump is None else np.asarray(world.bump, dtype=bool)[ws],
        shape=world.shape,
        moves=world.moves,
        crash=None if world.crash is None else np.asarray(world.crash, dtype=bool)[ws],
        regions=world.regions,
        description=world.description,
        display=world.display,
        cell_of=world.cells()[ws],
    )


class Lifted(Mapping[str, np.ndarray]):
    """A world's labels read at each product state's world state, each lifted when first
    asked for (a product has several states per cell, and most passes read a few labels)."""

    def __init__(self, labels: Mapping[str, np.ndarray], world_state: np.ndarray) -> None:
        self._labels = labels
        self._world_state = world_state
        self._lifted: dict[str, np.ndarray] = {}

    def __getitem__(self, name: str) -> np.ndarray:
        found = self._lifted.get(name)
        if found is None:
            found = np.asarray(self._labels[name], dtype=bool)[self._world_state]
            self._lifted[name] = found
        return found

    def __iter__(self) -> Iterator[str]:
        return iter(self._labels)

    def __len__(self) -> int:
        return len(self._labels)

    def __contains__(self, name: object) -> bool:
        return name in self._labels
