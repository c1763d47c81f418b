"""A shield's world and property as a model for Storm (DRN) and PRISM (docs/storm.md).

The exported MDP is the world model with the safety rules made visible, so that Storm's
`Pmin=? [F "bad"] = 0` states are exactly shieldlang's winning region:

- states `0..S-1` are shieldlang's own states; sink states come after them;
- a forbidden pair (`never leave grid`, `never go D in L`, `never take L`) leads with
  probability 1 to the sink `forbidden`, labelled `bad`;
- the states of `never enter` and `never come within` carry `bad`; the start carries `init`,
  terminal states `terminal`, and every world label its own name (a label that would clash with
  one of these is exported as `spec_NAME`);
- a terminal state is absorbing: every action stays (the episode is over, nothing is left to
  guarantee, as in shieldlang);
- each action's reward is its expected reward in the world.

With probabilistic rules the model is the *product with the qualitative shield*: shieldlang
bounds `Pmin` over the actions the qualitative shield allows, so every pair it does not allow
leads to a sink labelled `blocked` (and `bad`): `forbidden` for forbidden pairs, `unsafe` for
the others. The zero set of `F "bad"` is still the qualitative winning region, and
`Pmin=? [F ("L" | "blocked")]` is shieldlang's `Pmin` of the rule on `L`.

Under `lookahead 1` the winning region is every state outside `bad`, and the property exported
is the one-step one: `Pmin=? [X "bad"] = 0` where some action breaks no rule on the next step.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from shieldlang.interop import _text as T
from shieldlang.lang.spec import Spec
from shieldlang.lang.syntax import NeverEnter, SafetyRule
from shieldlang.synthesis.safety import SafetyResult, compile_safety
from shieldlang.worlds.model import WorldModel

#: Labels the export gives a meaning of its own; a world label of that name gets a prefix.
RESERVED_LABELS = frozenset({"init", "bad", "terminal", "forbidden", "blocked", "unsafe", "deadlock"})

#: Words PRISM reserves: an action called one of them gets a trailing `_` in the PRISM file.
PRISM_KEYWORDS = frozenset(
    "A bool clock const ctmc C double dtmc E endinit endinvariant endmodule endrewards endsystem false formula filter func "
    "F global G init invariant I int label max mdp min module X nondeterministic Pmax Pmin P probabilistic prob pta rate "
    "rewards Rmax Rmin R S stochastic system true U W".split()
)

#: How many states one block of the DRN or PRISM text covers (bounds the memory of a block).
BLOCK = 65_536

_IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")


@dataclass(frozen=True)
class Property:
    """One line of the properties file: a name, Storm's formula and what it means."""

    name: str
    formula: str
    meaning: str
    #: the rule's index in the safety block (probabilistic rules), else None
    rule: int | None = None
    #: the probabilistic rule's bound, else None
    threshold: float | None = None


@dataclass(frozen=True, eq=False)
class ExportedModel:
    """The MDP that is written out: N = S + len(sinks) states, A actions, K slots.

    next_state  int64   [N, A, K]  successors (a sink's only action is action 0)
    probability float64 [N, A, K]  0 in unused slots
    available   bool    [N, A]     the action exists in that state (all but a sink's 0)
    reward      float64 [N, A]     expected reward
    labels      name -> bool [N], in the order they are written
    """

    name: str
    next_state: np.ndarray
    probability: np.ndarray
    available: np.ndarray
    reward: np.ndarray
    action_names: tuple[str, ...]
    labels: Mapping[str, np.ndarray]
    n_world: int
    sinks: tuple[str, ...]
    shape: tuple[int, int] | None
    properties: tuple[Property, ...]
    #: world label -> its name in the export
    label_names: Mapping[str, str]
    lookahead: int | None = None

    @property
    def n_states(self) -> int:
        return int(self.next_state.shape[0])

    @property
    def n_actions(self) -> int:
        return int(self.next_state.shape[1])

    @property
    def n_choices(self) -> int:
        return int(np.count_nonzero(self.available))

    @property
    def product(self) -> bool:
        """Whether pairs outside the qualitative shield are cut off (probabilistic rules)."""
        return "blocked" in self.labels

    def sink(self, name: str) -> int:
        """The state number of a sink (`forbidden`, `unsafe`)."""
        return self.n_world + self.sinks.index(name)

    def state_name(self, state: int) -> str:
        """`(row, col)`, `state N`, or `sink forbidden`: how the cross-check names a state."""
        if state >= self.n_world:
            return f"sink {self.sinks[state - self.n_world]}"
        if self.shape is None:
            return f"state {state}"
        row, col = divmod(state, self.shape[1])
        return f"(row {row}, col {col})"


# ---------------------------------------------------------------- building the model


def qualitative_rules(rules: Sequence[SafetyRule]) -> tuple[SafetyRule, ...]:
    return tuple(r for r in rules if not (isinstance(r, NeverEnter) and r.probability is not None))


def probabilistic_rules(rules: Sequence[SafetyRule]) -> tuple[tuple[int, NeverEnter], ...]:
    return tuple((i, r) for i, r in enumerate(rules) if isinstance(r, NeverEnter) and r.probability is not None)


def export_model(
    world: WorldModel,
    rules: Sequence[SafetyRule],
    lookahead: int | None = None,
    *,
    name: str = "shield",
    qualitative: SafetyResult | None = None,
) -> ExportedModel:
    """The exported MDP of `world` under the safety `rules` (see the module docstring).

    `qualitative` is the safety pass of the qualitative rules alone when the caller has it
    (the compiler's, for a spec without probabilistic rules); otherwise it is computed.
    """
    qual_rules = qualitative_rules(rules)
    prob_rules = probabilistic_rules(rules)
    if qualitative is None:
        qualitative = compile_safety(world, qual_rules, lookahead)
    n_world, n_actions, n_slots = world.n_states, world.n_actions, world.n_successors
    terminal = np.asarray(world.terminal, dtype=bool)
    moving = ~terminal[:, None]
    forbidden = np.asarray(qualitative.forbidden, dtype=bool) & moving
    if prob_rules:
        unsafe = ~np.asarray(qualitative.safe, dtype=bool) & ~forbidden & moving
    else:
        unsafe = np.zeros_like(forbidden)
    sinks = tuple(sink for sink, pairs in (("forbidden", forbidden), ("unsafe", unsafe)) if pairs.any())
    n_states = n_world + len(sinks)

    next_state = np.empty((n_states, n_actions, n_slots), dtype=np.int64)
    probability = np.zeros((n_states, n_actions, n_slots), dtype=np.float64)
    next_state[:n_world] = world.next_state
    probability[:n_world] = world.probability
    reward = np.zeros((n_states, n_actions), dtype=np.float64)
    reward[:n_world] = (world.probability * world.reward).sum(axis=2)
    reward[:n_world][terminal] = 0.0
    # Terminal states stay; forbidden (and, in the product, unsafe) pairs go to their sink.
    redirect = np.broadcast_to(terminal[:, None], (n_world, n_actions)).copy()
    targets = np.broadcast_to(np.arange(n_world)[:, None], (n_world, n_actions)).copy()
    for sink, pairs in (("forbidden", forbidden), ("unsafe", unsafe)):
        if sink in sinks:
            redirect |= pairs
            targets[pairs] = n_world + sinks.index(sink)
    _point(next_state[:n_world], probability[:n_world], redirect, targets[redirect])
    available = np.ones((n_states, n_actions), dtype=bool)
    available[n_world:, 1:] = False
    sink_states = np.arange(n_world, n_states)
    next_state[n_world:] = sink_states[:, None, None]
    probability[n_world:] = 0.0
    probability[n_world:, 0, 0] = 1.0

    label_names = _label_names(world.state_labels)
    labels: dict[str, np.ndarray] = {}

    def flag(values: np.ndarray, *sink_names: str) -> np.ndarray:
        out = np.zeros(n_states, dtype=bool)
        out[:n_world] = values
        for sink in sink_names:
            if sink in sinks:
                out[n_world + sinks.index(sink)] = True
        return out

    start = np.zeros(n_world, dtype=bool)
    start[np.asarray(world.start, dtype=np.int64).reshape(-1)] = True
    labels["init"] = flag(start)
    labels["bad"] = flag(np.asarray(qualitative.bad, dtype=bool), *sinks)
    labels["terminal"] = flag(terminal)
    if "forbidden" in sinks:
        labels["forbidden"] = flag(np.zeros(n_world, dtype=bool), "forbidden")
    if prob_rules:
        labels["blocked"] = flag(np.zeros(n_world, dtype=bool), *sinks)
    if "unsafe" in sinks:
        labels["unsafe"] = flag(np.zeros(n_world, dtype=bool), "unsafe")
    for world_name, exported in label_names.items():
        labels[exported] = flag(np.asarray(world.state_labels[world_name], dtype=bool))

    shape = world.shape if world.shape is not None and world.shape[0] * world.shape[1] == n_world else None
    return ExportedModel(
        name=name,
        next_state=next_state,
        probability=probability,
        available=available,
        reward=reward,
        action_names=tuple(str(a) for a in world.action_names),
        labels=labels,
        n_world=n_world,
        sinks=sinks,
        shape=shape,
        properties=_properties(rules, lookahead, label_names, labels),
        label_names=label_names,
        lookahead=lookahead,
    )


def spec_model(spec: Spec) -> ExportedModel:
    """The exported MDP of a checked spec, from the compiler's own world model."""
    from shieldlang.synthesis.compiler import compile_tables

    result = compile_tables(spec)
    rules = spec.safety_rules
    qualitative = result.safety if not probabilistic_rules(rules) else None
    return export_model(result.world, rules, spec.lookahead, name=spec.name, qualitative=qualitative)


def _point(next_state: np.ndarray, probability: np.ndarray, where: np.ndarray, target: np.ndarray) -> None:
    """Make the pairs `where` go to `target` with probability 1 (slot 0; the rest unused)."""
    next_state[where] = target[:, None]
    probability[where] = 0.0
    probability[where, 0] = 1.0


def _label_names(state_labels: Mapping[str, np.ndarray]) -> dict[str, str]:
    names: dict[str, str] = {}
    for name in state_labels:
        exported = re.sub(r"[^A-Za-z0-9_]", "_", name)
        if not _IDENTIFIER.match(exported):
            exported = "_" + exported
        while exported in RESERVED_LABELS or exported in names.values():
            exported = "spec_" + exported
        names[name] = exported
    return names


def _properties(
    rules: Sequence[SafetyRule], lookahead: int | None, label_names: Mapping[str, str], labels: Mapping[str, np.ndarray]
) -> tuple[Property, ...]:
    """The properties file's lines. A label no state carries is written `false`: Storm knows
    only the labels of a DRN file that some state has."""

    def atom(name: str) -> str:
        return f'"{name}"' if name in labels and bool(np.any(labels[name])) else "false"

    out: list[Property] = []
    bad = atom("bad")
    if lookahead == 1:
        out.append(
            Property(
                "one_step",
                f"Pmin=? [X {bad}]",
                "lookahead 1: = 0 where some action breaks no rule on the next step (the winning region is every state outside bad)",
            )
        )
    else:
        out.append(Property("winning", f"Pmin=? [F {bad}]", "= 0 exactly on shieldlang's winning region"))
    for index, rule in probabilistic_rules(rules):
        label = label_names.get(rule.label, rule.label)
        blocked = atom("blocked")
        target = f"({atom(label)} | {blocked})" if blocked != "false" else atom(label)
        threshold = float(rule.probability)  # type: ignore[arg-type]
        bound = T.number_text(threshold)
        out.append(
            Property(
                f"pmin_{index}",
                f"Pmin=? [F {target}]",
                f"rule {index + 1}: the least probability of entering {label} under the qualitative shield (shieldlang's Pmin)",
                rule=index,
                threshold=threshold,
            )
        )
        out.append(
            Property(
                f"within_{index}",
                f"Pmin<={bound} [F {target}]",
                f"rule {index + 1}: the states where some allowed play keeps that probability at most {bound}",
                rule=index,
                threshold=threshold,
            )
        )
    return tuple(out)


# ---------------------------------------------------------------- the files


def properties_text(model: ExportedModel) -> str:
    """The `.props` file: one named property a line, each with its meaning above it."""
    lines = [f"// What the shield `{model.name}` guarantees, in Storm's and PRISM's property language."]
    for prop in model.properties:
        lines.append(f"// {prop.meaning}")
        lines.append(f'"{prop.name}": {prop.formula};')
    return "\n".join(lines) + "\n"


def drn_bytes(model: ExportedModel) -> bytes:
    """Storm's explicit format (DRN): states in shieldlang's numbering, valuations as comments."""
    header = (
        f"// shieldlang export of `{model.name}` (docs/storm.md): states 0..{model.n_world - 1} are shieldlang's,"
        f" then the sinks {', '.join(model.sinks) or '(none)'}\n"
        "@type: MDP\n@value_type: double\n@parameters\n\n@reward_models\nreward\n"
        f"@nr_states\n{model.n_states}\n@nr_choices\n{model.n_choices}\n@model\n"
    )
    parts = [header.encode("utf-8")]
    label_text = _label_sets(model, prefix=" ", separator=" ")
    actions = [f"\taction {name} [" for name in (*model.action_names, _sink_action(model.action_names))]
    ids = T.ints(np.arange(model.n_states))  # each state's number, formatted once
    for lo in range(0, model.n_states, BLOCK):
        hi = min(lo + BLOCK, model.n_states)
        parts.append(_drn_block(model, lo, hi, label_text, actions, ids))
    return b"".join(parts)


def _drn_block(
    model: ExportedModel, lo: int, hi: int, label_text: tuple[list[str], np.ndarray], actions: list[str], ids: np.ndarray
) -> bytes:
    """One block of states: each state's line, its valuation, then per action its line and one
    line per successor, all written in place into one byte matrix (a row per state)."""
    n = hi - lo
    states = np.arange(lo, hi)
    table, index = label_text
    n_actions, n_slots = model.n_actions, model.next_state.shape[2]
    state_parts: list[T.Part] = ["state ", ids[lo:hi], " [0]", T.words(table, index[lo:hi]), "\n", _drn_valuation(model, states)]
    action_index = np.where(states[:, None] >= model.n_world, n_actions, np.arange(n_actions)[None, :])
    action_parts: list[T.Part] = [T.words(actions, action_index), T.numbers(model.reward[lo:hi]), "]\n"]
    probability = model.probability[lo:hi]
    slot_parts: list[T.Part] = ["\t\t", ids[model.next_state[lo:hi].reshape(-1)], " : ", T.numbers(probability), "\n"]
    state_width, action_width, slot_width = T.width(state_parts), T.width(action_parts), T.width(slot_parts)
    pair_width = action_width + n_slots * slot_width
    out = np.zeros((n, state_width + n_actions * pair_width), dtype=np.uint8)
    T.fill(out[:, :state_width], state_parts)
    pairs = T.split(out[:, state_width:], (n, n_actions, pair_width))
    T.fill(pairs[:, :, :action_width], action_parts)
    slots = T.split(pairs[:, :, action_width:], (n, n_actions, n_slots, slot_width))
    T.fill(slots, slot_parts)
    available = model.available[lo:hi]
    pairs[~available] = 0
    slots[~((probability > 0) & available[:, :, None])] = 0
    return T.text(out)


def _drn_valuation(model: ExportedModel, states: np.ndarray) -> np.ndarray:
    """`//[row=1 & col=2]` under each grid state, `//[sink=forbidden]` under a sink."""
    n = states.size
    world = states < model.n_world
    if model.shape is not None:
        rows, cols = np.divmod(np.where(world, states, 0), model.shape[1])
        cell = T.line(T.const("//[row=", n), T.ints(rows), T.const(" & col=", n), T.ints(cols), T.const("]\n", n))
        cell = T.blank(cell, world)
    else:
        cell = np.zeros((n, 1), dtype=np.uint8)
    sink_text = [f"//[sink={s}]\n" for s in model.sinks] or [""]
    sink = T.blank(T.words(sink_text, np.clip(states - model.n_world, 0, None)), ~world)
    return T.line(cell, sink)


def _label_sets(model: ExportedModel, prefix: str, separator: str) -> tuple[list[str], np.ndarray]:
    """Each state's labels as one string from a table of the distinct label sets."""
    names = list(model.labels)
    matrix = np.stack([np.asarray(model.labels[n], dtype=bool) for n in names], axis=1) if names else np.zeros((model.n_states, 0), bool)
    packed = np.packbits(matrix, axis=1, bitorder="little") if names else np.zeros((model.n_states, 1), np.uint8)
    codes = packed.view(np.dtype((np.void, packed.shape[1]))).reshape(-1)
    distinct, first, inverse = np.unique(codes, return_index=True, return_inverse=True)
    table = []
    for row in first:
        present = [names[i] for i in np.flatnonzero(matrix[row])]
        table.append(prefix + separator.join(present) if present else "")
    return table, inverse.reshape(-1)


def prism_bytes(model: ExportedModel) -> bytes:
    """A PRISM MDP: variables `row`, `col` (and `sink`) for a grid, else `s`; one command per
    state and action, named after the action; labels as expressions; rewards `reward`."""
    grid = model.shape is not None
    names = [_prism_action(a) for a in model.action_names]
    out = [
        f"// shieldlang export of `{model.name}` (docs/storm.md)\n".encode(),
        b"mdp\n\nmodule world\n",
    ]
    if grid:
        assert model.shape is not None
        rows, cols = model.shape
        out.append(f"  row : [0..{rows - 1}];\n  col : [0..{cols - 1}];\n".encode())
        if model.sinks:
            out.append(f"  sink : [0..{len(model.sinks)}];\n".encode())
    else:
        out.append(f"  s : [0..{model.n_states - 1}];\n".encode())
    guard, update = _prism_state_text(model)
    for lo in range(0, model.n_states, BLOCK):
        out.append(_prism_commands(model, lo, min(lo + BLOCK, model.n_states), names, guard, update))
    out.append(b"endmodule\n\n")
    out.append(b"init " + _prism_disjunction(guard, model.labels["init"]) + b" endinit\n\n")
    for label, members in model.labels.items():
        if label == "init":
            continue
        out.append(f'label "{label}" = '.encode() + _prism_disjunction(guard, members) + b";\n")
    out.append(b'\nrewards "reward"\n')
    nonzero = model.available & (model.reward != 0)
    s_index, a_index = np.nonzero(nonzero)
    if s_index.size:
        out.append(
            T.text(
                T.line(
                    T.words([f"  [{n}] " for n in names], a_index),
                    guard[s_index],
                    T.const(" : ", s_index.size),
                    T.numbers(model.reward[s_index, a_index]),
                    T.const(";\n", s_index.size),
                )
            )
        )
    out.append(b"endrewards\n")
    return b"".join(out)


def _prism_action(name: str) -> str:
    name = re.sub(r"[^A-Za-z0-9_]", "_", name)
    if not _IDENTIFIER.match(name):
        name = "_" + name
    return name + "_" if name in PRISM_KEYWORDS else name


def _prism_state_text(model: ExportedModel) -> tuple[np.ndarray, np.ndarray]:
    """Per state: its guard (`sink=0 & row=1 & col=2`) and the update that enters it."""
    n = model.n_states
    states = np.arange(n)
    world = states < model.n_world
    sink_number = np.where(world, 0, states - model.n_world + 1)
    if model.shape is not None and not model.sinks:
        rows, cols = np.divmod(states, model.shape[1])
        guard = T.line(T.const("row=", n), T.ints(rows), T.const(" & col=", n), T.ints(cols))
        update = T.line(T.const("(row'=", n), T.ints(rows), T.const(")&(col'=", n), T.ints(cols), T.const(")", n))
    elif model.shape is not None:
        rows, cols = np.divmod(np.where(world, states, 0), model.shape[1])
        guard = T.line(T.const("sink=", n), T.ints(sink_number), T.const(" & row=", n), T.ints(rows), T.const(" & col=", n), T.ints(cols))
        guard_sink = T.line(T.const("sink=", n), T.ints(sink_number))
        guard = np.where(world[:, None], guard, _pad(guard_sink, guard.shape[1]))
        # A world state's sink is 0 already (no move leaves a sink): only entering a sink sets it.
        update = T.line(T.const("(row'=", n), T.ints(rows), T.const(")&(col'=", n), T.ints(cols), T.const(")", n))
        update_sink = T.line(T.const("(row'=0)&(col'=0)&(sink'=", n), T.ints(sink_number), T.const(")", n))
        longest = max(update.shape[1], update_sink.shape[1])
        update = np.where(world[:, None], _pad(update, longest), _pad(update_sink, longest))
    else:
        guard = T.line(T.const("s=", n), T.ints(states))
        update = T.line(T.const("(s'=", n), T.ints(states), T.const(")", n))
    return np.ascontiguousarray(guard), np.ascontiguousarray(update)


def _sink_action(names: Sequence[str]) -> str:
    """The action of a sink state's self-loop: `absorb`, unless the world has one."""
    name = "absorb"
    while name in names:
        name += "_"
    return name


def _pad(field: np.ndarray, width: int) -> np.ndarray:
    out = np.zeros((field.shape[0], width), dtype=np.uint8)
    out[:, : field.shape[1]] = field
    return out


def _prism_commands(model: ExportedModel, lo: int, hi: int, names: list[str], guard: np.ndarray, update: np.ndarray) -> bytes:
    n_actions, n_slots = model.n_actions, model.next_state.shape[2]
    pairs = (hi - lo) * n_actions
    probability = model.probability[lo:hi].reshape(pairs, n_slots)
    possible = probability > 0
    first = np.cumsum(possible, axis=1) == 1
    state_of_pair = np.repeat(np.arange(lo, hi), n_actions)
    slot = T.line(
        T.words([" + ", " "], (first & possible).reshape(-1)),
        T.numbers(probability),
        T.const(":", pairs * n_slots),
        update[model.next_state[lo:hi].reshape(-1)],
    )
    slot = T.blank(slot, possible.reshape(-1))
    command_names = [f"  [{n}] " for n in names] + [f"  [{_sink_action(names)}] "]
    action_index = np.tile(np.arange(n_actions), hi - lo)
    is_sink = state_of_pair >= model.n_world
    action_index = np.where(is_sink, n_actions, action_index)
    head = T.line(T.words(command_names, action_index), guard[state_of_pair], T.const(" ->", pairs))
    command = T.line(head, slot.reshape(pairs, -1), T.const(";\n", pairs))
    command = T.blank(command, model.available[lo:hi].reshape(-1))
    return T.text(command)


def _prism_disjunction(guard: np.ndarray, members: np.ndarray) -> bytes:
    states = np.flatnonzero(members)
    if states.size == 0:
        return b"false"
    n = states.size
    joined = T.line(T.words(["(", " | ("], (np.arange(n) > 0).astype(np.intp)), guard[states], T.const(")", n))
    return T.text(joined)


def write_files(model: ExportedModel, drn: str | Path | None = None, prism: str | Path | None = None) -> list[Path]:
    """Write the DRN and/or PRISM file, each with its `.props` beside it; the paths written."""
    written: list[Path] = []
    props = properties_text(model).encode("utf-8")
    for path, render in ((drn, drn_bytes), (prism, prism_bytes)):
        if path is None:
            continue
        path = Path(path)
        path.write_bytes(render(model))
        props_path = path.with_suffix(".props")
        props_path.write_bytes(props)
        written += [path, props_path]
    return written
