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
from typing import Any

import numpy as np

from shieldlang.interop import _text as T
from shieldlang.lang.spec import Spec
from shieldlang.lang.syntax import NeverEnter, SafetyRule
from shieldlang.synthesis.safety import SafetyResult, compile_safety, moving_into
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

    next_state  int32   [N, A, K]  successors (a sink's only action is action 0; int64 past 2**31)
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
    #: a PRISM world's variables: name -> value in each world state (int [n_world]); the DRN
    #: valuations and the PRISM file's variables then are the model's own
    variables: Mapping[str, np.ndarray] | None = None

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
        if self.variables and self.shape is None:
            return "(" + " & ".join(f"{name}={int(values[state])}" for name, values in self.variables.items()) + ")"
        if self.shape is None:
            return f"state {state}"
        row, col = divmod(state, self.shape[1])
        return f"(row {row}, col {col})"


# ---------------------------------------------------------------- building the model


def qualitative_rules(rules: Sequence[SafetyRule]) -> tuple[SafetyRule, ...]:
    return tuple(r for r in rules if not (isinstance(r, NeverEnter) and r.probability is not None))


class _Reindexed:
    """A product's rules over time (`compile_safety`'s `history`) for a sublist of the spec's
    rules: index `i` of the sublist is the spec's rule `original[i]`."""

    def __init__(self, history: Any, original: Sequence[int]) -> None:
        self.history = history
        self.original = list(original)

    def handles(self, rule: SafetyRule) -> bool:
        return bool(self.history.handles(rule))

    def bad_states(self, index: int, rule: SafetyRule, ctx: Any) -> np.ndarray:
        return np.asarray(self.history.bad_states(self.original[index], rule, ctx))


def qualitative_safety(world: WorldModel, rules: Sequence[SafetyRule], lookahead: int | None, history: Any = None) -> SafetyResult:
    """The safety pass of the rules without a probability (over a product: with its rules
    over time, `history`, told the spec's own rule numbers)."""
    kept = [i for i, r in enumerate(rules) if not (isinstance(r, NeverEnter) and r.probability is not None)]
    sub = [rules[i] for i in kept]
    if history is None:
        return compile_safety(world, sub, lookahead)
    return compile_safety(world, sub, lookahead, history=_Reindexed(history, kept))  # type: ignore[arg-type]


def probabilistic_rules(rules: Sequence[SafetyRule]) -> tuple[tuple[int, NeverEnter], ...]:
    return tuple((i, r) for i, r in enumerate(rules) if isinstance(r, NeverEnter) and r.probability is not None)


def export_model(
    world: WorldModel,
    rules: Sequence[SafetyRule],
    lookahead: int | None = None,
    *,
    name: str = "shield",
    qualitative: SafetyResult | None = None,
    variables: Mapping[str, np.ndarray] | None = None,
    history: Any = None,
) -> ExportedModel:
    """The exported MDP of `world` under the safety `rules` (see the module docstring).

    `qualitative` is the safety pass of the qualitative rules alone when the caller has it
    (the compiler's, for a spec without probabilistic rules); otherwise it is computed.
    `variables` (name -> value per state: a PRISM world's own, or a product's cell and monitor
    state) name the states in both files; `history` is a product's rules over time.
    An action a state does not offer (`world.available`) is not written: it is no choice.
    """
    prob_rules = probabilistic_rules(rules)
    if qualitative is None:
        qualitative = qualitative_safety(world, rules, lookahead, history)
    n_world, n_actions, n_slots = world.n_states, world.n_actions, world.n_successors
    terminal = np.asarray(world.terminal, dtype=bool)
    offered = np.ones((n_world, n_actions), dtype=bool) if world.available is None else np.asarray(world.available, dtype=bool)
    # A terminal state offers every action, each staying (the episode is over).
    offered = offered | terminal[:, None]
    moving = ~terminal[:, None]
    forbidden = np.asarray(qualitative.forbidden, dtype=bool) & moving & offered
    if prob_rules:
        unsafe = ~np.asarray(qualitative.safe, dtype=bool) & ~forbidden & moving & offered
    else:
        unsafe = np.zeros_like(forbidden)
    sinks = tuple(sink for sink, pairs in (("forbidden", forbidden), ("unsafe", unsafe)) if pairs.any())
    # Moves into a moving agent's cell (worlds.agents) under a probabilistic rule about it go to
    # a sink of the agent's label, so Storm's reach probability counts them as shieldlang does.
    into: dict[str, np.ndarray] = {}
    for _, rule in prob_rules:
        slots = moving_into(world, NeverEnter(rule.label))
        if slots is not None and slots.any():
            into[rule.label] = slots
    kept = sinks
    sinks = sinks + tuple(f"into_{label}" for label in into)
    n_states = n_world + len(sinks)

    # int32 states where they fit: a 4-million-state grid's arrays are the export's memory.
    index_type = np.int32 if n_states < 2**31 - 1 else np.int64
    next_state = np.empty((n_states, n_actions, n_slots), dtype=index_type)
    probability = np.zeros((n_states, n_actions, n_slots), dtype=np.float64)
    next_state[:n_world] = world.next_state
    probability[:n_world] = world.probability
    reward = np.zeros((n_states, n_actions), dtype=np.float64)
    np.einsum("sak,sak->sa", world.probability, world.reward, out=reward[:n_world])
    reward[:n_world][terminal] = 0.0
    # Terminal states stay; forbidden (and, in the product, unsafe) pairs go to their sink.
    redirect = np.broadcast_to(terminal[:, None], (n_world, n_actions)).copy()
    targets = np.broadcast_to(np.arange(n_world, dtype=index_type)[:, None], (n_world, n_actions)).copy()
    for sink, pairs in (("forbidden", forbidden), ("unsafe", unsafe)):
        if sink in sinks:
            redirect |= pairs
            targets[pairs] = n_world + sinks.index(sink)
    _point(next_state[:n_world], probability[:n_world], redirect, targets[redirect])
    for label, slots in into.items():
        next_state[:n_world][slots & ~redirect[:, :, None]] = n_world + sinks.index(f"into_{label}")
    available = np.ones((n_states, n_actions), dtype=bool)
    available[:n_world] = offered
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
    labels["bad"] = flag(np.asarray(qualitative.bad, dtype=bool), *kept)
    labels["terminal"] = flag(terminal)
    if "forbidden" in sinks:
        labels["forbidden"] = flag(np.zeros(n_world, dtype=bool), "forbidden")
    if prob_rules:
        labels["blocked"] = flag(np.zeros(n_world, dtype=bool), *kept)
    if "unsafe" in sinks:
        labels["unsafe"] = flag(np.zeros(n_world, dtype=bool), "unsafe")
    for world_name, exported in label_names.items():
        labels[exported] = flag(np.asarray(world.state_labels[world_name], dtype=bool), f"into_{world_name}")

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
        variables=None if variables is None else {k: np.asarray(v, dtype=np.int64) for k, v in variables.items()},
    )


def spec_model(spec: Spec) -> ExportedModel:
    """The exported MDP of a checked spec, from the compiler's own world model."""
    from shieldlang.synthesis.compiler import compile_tables

    result = compile_tables(spec)
    rules = spec.safety_rules
    qualitative = result.safety if not probabilistic_rules(rules) else None
    product = getattr(result, "product", None)
    variables = world_variables(spec, result.world) if product is None else product_variables(product)
    history = None if product is None else product.rules
    return export_model(result.world, rules, spec.lookahead, name=spec.name, qualitative=qualitative, variables=variables, history=history)


def product_variables(product: Any) -> dict[str, np.ndarray] | None:
    """A product's states in a person's words: the robot's `row` and `col` (a grid's), the
    world's own state `world` where it is more than a cell (agents), and the `monitor` state.
    None when these do not tell the states apart."""
    base = product.base
    world_state = np.asarray(product.map.world_state, dtype=np.int64)
    monitor = np.asarray(product.map.monitor_state, dtype=np.int64)
    out: dict[str, np.ndarray] = {}
    if base.shape is not None:
        cell = base.cells()[world_state]
        out["row"], out["col"] = np.divmod(cell, base.shape[1])
        if base.cell_of is not None:
            out["world"] = world_state
    else:
        out["world"] = world_state
    out["monitor"] = monitor
    stacked = np.stack(list(out.values()), axis=1)
    if np.unique(stacked, axis=0).shape[0] != stacked.shape[0]:
        return None
    return out


def world_variables(spec: Spec, world: WorldModel) -> dict[str, np.ndarray] | None:
    """A PRISM world's own variables (name -> value per state) when its states are the
    model's (not a grid, which reads as row and col anyway); a grid with moving agents' row
    and col of the robot, then each walker's step on its route (`NAME_step`) and each
    wanderer's cell (`NAME_row`, `NAME_col`); None for every other world."""
    from shieldlang.lang.syntax import PrismWorld

    motion = getattr(world, "motion", None)  # worlds.agents.AgentMotion
    if motion is not None and world.shape is not None:
        cols = world.shape[1]
        config = np.arange(world.n_states, dtype=np.int64) // (world.shape[0] * cols)
        cells = world.cells()
        variables: dict[str, np.ndarray] = {"row": cells // cols, "col": cells % cols}
        for index, name in enumerate(motion.names):
            if motion.kinds[index] == "walks":
                variables[f"{name}_step"] = motion.positions[index][config]
            else:
                variables[f"{name}_row"], variables[f"{name}_col"] = np.divmod(motion.cells[index][config], cols)
        return variables

    if not isinstance(spec.world, PrismWorld) or world.shape is not None:
        return None
    from shieldlang.worlds.prism import prism_table

    table = prism_table(spec.world, spec.filename)
    if table.n_states != world.n_states or not table.variables:
        return None
    return dict(table.variables)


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
    """`//[row=1 & col=2]` under each grid state (a PRISM world's own variables under its
    states), `//[sink=forbidden]` under a sink."""
    n = states.size
    world = states < model.n_world
    if model.variables:
        inside = np.where(world, states, 0)
        parts: list[np.ndarray] = [T.const("//[", n)]
        for i, (name, values) in enumerate(model.variables.items()):
            column = np.asarray(values, dtype=np.int64)[inside]
            parts.append(T.line(T.const(("" if i == 0 else " & ") + f"{name}=", n), T.signed(column)))
        parts.append(T.const("]\n", n))
        cell = T.blank(T.line(*parts), world)
    elif model.shape is not None:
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
    """A PRISM MDP whose variables a person can read: `row`, `col` for a grid, a PRISM world's
    own variables, else `s`; `sink` (0 in every world state) when there are sinks.

    The commands are grouped, so a large world writes a short file: pairs with the same action
    and the same outcomes relative to their state (`(row'=row-1)` with probability 1, say, or
    the sink `forbidden`) share commands, whose guards list the states as runs along the last
    variable (`row=3 & col>=4 & col<=9`), at most `RUNS_PER_COMMAND` runs a command. Labels,
    the initial states and the rewards are written as runs the same way."""
    names = [_prism_action(a) for a in model.action_names]
    variables, sink_var = _prism_variables(model)
    world_vars = [v for v in variables if v[0] != sink_var]
    out = [
        f"// shieldlang export of `{model.name}` (docs/storm.md)\n".encode(),
        b"mdp\n\nmodule world\n",
    ]
    for name, _, lower, upper in variables:
        out.append(f"  {name} : [{lower}..{upper}];\n".encode())
    writer = _RunWriter(model, world_vars, sink_var)
    out.append(writer.commands(names))
    out.append(b"endmodule\n\n")
    out.append(b"init " + writer.disjunction(np.asarray(model.labels["init"], dtype=bool)) + b" endinit\n\n")
    for label, members in model.labels.items():
        if label == "init":
            continue
        out.append(f'label "{label}" = '.encode() + writer.disjunction(np.asarray(members, dtype=bool)) + b";\n")
    out.append(b'\nrewards "reward"\n')
    out.append(writer.rewards(names))
    out.append(b"endrewards\n")
    return b"".join(out)


#: How many runs of states one command's guard (or one reward line) lists.
RUNS_PER_COMMAND = 64

#: Runs per parenthesised group of a long label or `init` disjunction (Storm's expression parser
#: stops at a nesting depth of 10 000, and a flat `a | b | ...` nests one level per term).
DISJUNCTION_GROUP = 1000


def _prism_variables(model: ExportedModel) -> tuple[list[tuple[str, np.ndarray, int, int]], str | None]:
    """(name, value in every exported state, lower, upper) of the PRISM file's variables, and
    the sink variable's name (None without one). The sink variable, when there are sinks and
    the world has variables of its own, comes first (a sink's other variables are at their
    lower bound); a world numbered by `s` numbers its sinks after its states."""
    n = model.n_states
    states = np.arange(n, dtype=np.int64)
    world = states < model.n_world
    columns: list[tuple[str, np.ndarray]] = []
    if model.variables:
        for name, values in model.variables.items():
            full = np.zeros(n, dtype=np.int64)
            full[: model.n_world] = np.asarray(values, dtype=np.int64)[: model.n_world]
            columns.append((name, full))
    elif model.shape is not None:
        rows, cols = np.divmod(np.where(world, states, 0), model.shape[1])
        columns = [("row", rows), ("col", cols)]
    else:
        return [("s", states, 0, max(n - 1, 0))], None
    out: list[tuple[str, np.ndarray, int, int]] = []
    for name, values in columns:
        lower = int(values[: model.n_world].min()) if model.n_world else 0
        upper = int(values[: model.n_world].max()) if model.n_world else 0
        if model.shape is not None and not model.variables:
            upper = (model.shape[0] if name == "row" else model.shape[1]) - 1
        values = np.where(world, values, lower)
        out.append((name, values, lower, upper))
    if model.sinks:
        taken = {name for name, _, _, _ in out}
        sink = "sink"
        while sink in taken:
            sink += "_"
        out.insert(0, (sink, np.where(world, 0, states - model.n_world + 1), 0, len(model.sinks)))
        return out, sink
    return out, None


class _RunWriter:
    """Guards as runs of states along the last variable, for commands, labels and rewards."""

    def __init__(self, model: ExportedModel, world_vars: Sequence[tuple[str, np.ndarray, int, int]], sink_var: str | None) -> None:
        self.model = model
        self.world_vars = list(world_vars)
        self.sink_var = sink_var
        self.values = np.stack([v for _, v, _, _ in world_vars], axis=1) if world_vars else np.zeros((model.n_states, 0), np.int64)
        all_vars = ([(sink_var, None)] if sink_var else []) + [(n, v) for n, v, _, _ in world_vars]
        self.all_names = [n for n, _ in all_vars]
        self.prefix = f"{sink_var}=0 & " if sink_var else ""
        self.n_world = model.n_world
        # Whether the state order already is the variables' lexicographic order (grids, `s`).
        self.ordered = not model.variables

    # ---- the states of a set, as runs

    def _order(self, states: np.ndarray, groups: np.ndarray | None = None) -> np.ndarray:
        """The permutation that sorts `states` by group, then by valuation."""
        if self.ordered:
            if groups is None:
                return np.arange(states.size)
            # Few groups: a 16-bit key sorts by radix, in one pass.
            small = groups.astype(np.uint16) if groups.size and int(groups.max()) < 1 << 16 else groups
            return np.argsort(small, kind="stable")
        keys = [self.values[states, i] for i in range(self.values.shape[1] - 1, -1, -1)]
        if groups is not None:
            keys.append(groups)
        return np.lexsort(keys) if keys else np.arange(states.size)

    def _runs(self, states: np.ndarray, groups: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(first state, last state, group) of each run; `states` sorted by group then valuation."""
        if states.size == 0:
            return states, states, groups
        new = np.ones(states.size, dtype=bool)
        if states.size > 1 and self.ordered:
            # States numbered in the variables' order (a grid's rows, or `s`): a run goes on to
            # the next state number unless that one starts a new row.
            last_var = self.values[:, -1]
            lowest = int(self.world_vars[-1][2])
            follows = (states[1:] == states[:-1] + 1) & (last_var[states[1:]] != lowest)
            new[1:] = ~((groups[1:] == groups[:-1]) & follows)
        elif states.size > 1:
            v = self.values[states]
            same_group = groups[1:] == groups[:-1]
            same_head = (v[1:, :-1] == v[:-1, :-1]).all(axis=1)
            next_last = v[1:, -1] == v[:-1, -1] + 1
            new[1:] = ~(same_group & same_head & next_last)
        starts = np.flatnonzero(new)
        ends = np.append(starts[1:], states.size) - 1
        return states[starts], states[ends], groups[starts]

    def _run_text(self, first: np.ndarray, last: np.ndarray) -> np.ndarray:
        """`(row=3 & col>=4 & col<=9)` per run (`(row=3 & col=4)` for one state)."""
        n = first.size
        parts: list[np.ndarray] = [T.const("(", n)]
        names = [name for name, _, _, _ in self.world_vars]
        for i, name in enumerate(names[:-1]):
            parts += [T.const(f"{name}=", n), T.signed(self.values[first, i]), T.const(" & ", n)]
        name = names[-1]
        lo, hi = self.values[first, -1], self.values[last, -1]
        single = lo == hi
        one = T.line(T.const(f"{name}=", n), T.signed(lo))
        span = T.line(T.const(f"{name}>=", n), T.signed(lo), T.const(f" & {name}<=", n), T.signed(hi))
        width = max(one.shape[1], span.shape[1])
        parts.append(np.where(single[:, None], _pad(one, width), _pad(span, width)))
        parts.append(T.const(")", n))
        return T.line(*parts)

    def _sink_guard(self, sink_state: int) -> str:
        if self.sink_var is not None:
            return f"{self.sink_var}={sink_state - self.n_world + 1}"
        return f"{self.world_vars[0][0]}={sink_state}"

    def _chunks(self, first: np.ndarray, last: np.ndarray, group: np.ndarray, heads: list[str], tails: list[str]) -> bytes:
        """Runs joined into lines: `heads[g]` before a line's first run, ` | ` between runs,
        `tails[g]` after its last; a new line every RUNS_PER_COMMAND runs or new group."""
        n = first.size
        if n == 0:
            return b""
        new_group = np.ones(n, dtype=bool)
        new_group[1:] = group[1:] != group[:-1]
        group_start = np.maximum.accumulate(np.where(new_group, np.arange(n), 0))
        opens = new_group | ((np.arange(n) - group_start) % RUNS_PER_COMMAND == 0)
        closes = np.append(opens[1:], True)
        head = T.blank(T.words(heads, group), opens)
        sep = T.blank(T.const(" | ", n), ~opens)
        tail = T.blank(T.words(tails, group), closes)
        return T.text(T.line(head, sep, self._run_text(first, last), tail))

    def disjunction(self, members: np.ndarray) -> bytes:
        """A label's states as `(run) | (run) | ...`, sinks by their own guard; `false` if none."""
        world = np.flatnonzero(members[: self.n_world])
        sinks = [int(s) for s in np.flatnonzero(members[self.n_world :]) + self.n_world]
        pieces: list[bytes] = []
        if world.size:
            order = self._order(world)
            states = world[order]
            first, last, _ = self._runs(states, np.zeros(states.size, dtype=np.int64))
            n, i = first.size, np.arange(first.size)
            fields = [T.blank(T.const(" | ", n), i > 0)]
            # Storm's parser nests `a | b | c ...` one level per term and stops at depth 10 000:
            # long disjunctions go in parenthesised groups of DISJUNCTION_GROUP, twice over.
            groups = [g for g in (DISJUNCTION_GROUP**2, DISJUNCTION_GROUP) if n > DISJUNCTION_GROUP]
            for size in groups:
                fields.append(T.blank(T.const("(", n), i % size == 0))
            fields.append(self._run_text(first, last))
            for size in reversed(groups):
                fields.append(T.blank(T.const(")", n), (i % size == size - 1) | (i == n - 1)))
            text = T.text(T.line(*fields))
            pieces.append((f"({self.prefix}(".encode() + text + b"))") if self.prefix else text)
        pieces += [f"({self._sink_guard(s)})".encode() for s in sinks]
        return b" | ".join(pieces) if pieces else b"false"

    # ---- commands

    def commands(self, names: list[str]) -> bytes:
        model = self.model
        n_world = self.n_world
        s_idx, a_idx = np.nonzero(model.available[:n_world])
        probability = model.probability[s_idx, a_idx]
        targets = model.next_state[s_idx, a_idx]
        possible = probability > 0
        to_sink = possible & (targets >= n_world)
        moving = possible & ~to_sink
        prob_values, prob_code = _distinct_values(np.where(possible, probability, 0.0).reshape(-1))
        prob_code = prob_code.reshape(probability.shape)
        # One key column per slot and variable: the change of that variable (relative update),
        # built one column at a time (no [pairs, slots, variables] array).
        columns: list[np.ndarray] = []
        for k in range(probability.shape[1]):
            columns.append(prob_code[:, k])
            columns.append(np.where(to_sink[:, k], targets[:, k] - n_world + 1, 0))
            for v in range(self.values.shape[1]):
                column = self.values[targets[:, k], v] - self.values[s_idx, v]
                columns.append(np.where(moving[:, k], column, 0))
        columns.append(a_idx)  # the most significant digit: commands come in action order
        group, representative = _group_codes(columns)
        del columns
        order = self._order(s_idx, group)
        states, groups = s_idx[order], group[order]
        first, last, run_group = self._runs(states, groups)
        heads, tails = [], []
        for pair in representative:
            delta = np.where(moving[pair][:, None], self.values[targets[pair]] - self.values[s_idx[pair]][None, :], 0)
            heads.append(f"  [{names[a_idx[pair]]}] {self.prefix}(")
            tails.append(
                ") -> "
                + self._updates(np.where(possible[pair], probability[pair], 0.0), targets[pair], delta, to_sink[pair], prob_values)
                + ";\n"
            )
        text = self._chunks(first, last, run_group, heads, tails)
        sink_name = _sink_action(names)
        for sink in range(n_world, model.n_states):
            text += f"  [{sink_name}] {self._sink_guard(sink)} -> 1:true;\n".encode()
        return text

    def _updates(
        self, probability: np.ndarray, targets: np.ndarray, delta: np.ndarray, to_sink: np.ndarray, prob_values: np.ndarray
    ) -> str:
        parts = []
        for k in np.flatnonzero(probability > 0):
            if to_sink[k]:
                sink = int(targets[k])
                assignments = [f"({name}'={int(values[sink])})" for name, values, _, _ in self.world_vars]
                if self.sink_var is not None:
                    assignments.append(f"({self.sink_var}'={sink - self.n_world + 1})")
                else:
                    assignments = [f"({self.world_vars[0][0]}'={sink})"]
                update = "&".join(assignments)
            else:
                changes = []
                for (name, _, _, _), d in zip(self.world_vars, delta[k]):
                    if d:
                        changes.append(f"({name}'={name}{'+' if d > 0 else '-'}{abs(int(d))})")
                update = "&".join(changes) or "true"
            parts.append(f"{T.number_text(float(probability[k]))}:{update}")
        return " + ".join(parts)

    # ---- rewards

    def rewards(self, names: list[str]) -> bytes:
        model = self.model
        nonzero = model.available[: self.n_world] & (model.reward[: self.n_world] != 0)
        s_idx, a_idx = np.nonzero(nonzero)
        if s_idx.size == 0:
            return b""
        values, code = _distinct_values(model.reward[s_idx, a_idx])
        group, representative = _group_codes([code, a_idx])
        order = self._order(s_idx, group)
        states, groups = s_idx[order], group[order]
        first, last, run_group = self._runs(states, groups)
        heads = [f"  [{names[a_idx[pair]]}] {self.prefix}(" for pair in representative]
        tails = [f") : {T.number_text(float(values[code[pair]]))};\n" for pair in representative]
        return self._chunks(first, last, run_group, heads, tails)


def _distinct_values(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The distinct values and each value's index among them (few distinct: no sort)."""
    distinct, inverse = T._distinct(np.asarray(values, dtype=np.float64).reshape(-1))
    return np.asarray(distinct, dtype=np.float64), np.asarray(inverse, dtype=np.int64)


def _group_codes(columns: Sequence[np.ndarray]) -> tuple[np.ndarray, list[int]]:
    """A group number per row of the key `columns` (equal keys, equal number, numbered in the
    order of the keys) and one row of each group. The columns are folded into one int64 code by
    mixed radix; a small code range is grouped through a table (linear), a large one by
    `np.unique`."""
    n = int(columns[0].size) if columns else 0
    if n == 0:
        return np.zeros(0, dtype=np.int64), []
    code = np.zeros(n, dtype=np.int64)
    radix = 1
    for column in columns:
        column = np.asarray(column, dtype=np.int64)
        low = int(column.min())
        span = int(column.max()) - low + 1
        if radix * span >= 1 << 62:
            stacked = np.stack([np.asarray(c, dtype=np.int64) for c in columns], axis=1)
            _, first, inverse = np.unique(stacked, axis=0, return_index=True, return_inverse=True)
            return inverse.reshape(-1).astype(np.int64), [int(i) for i in first]
        if span > 1:
            code += (column - low) * radix
        radix *= span
    if radix <= 1 << 24:
        present = np.zeros(radix, dtype=bool)
        present[code] = True
        number = np.cumsum(present) - 1
        member = np.zeros(radix, dtype=np.int64)
        member[code] = np.arange(n)  # any row of a group stands for it: they share the key
        return number[code], [int(i) for i in member[present]]
    _, first, inverse = np.unique(code, return_index=True, return_inverse=True)
    return inverse.reshape(-1).astype(np.int64), [int(i) for i in first]


def _prism_action(name: str) -> str:
    name = re.sub(r"[^A-Za-z0-9_]", "_", name)
    if not _IDENTIFIER.match(name):
        name = "_" + name
    return name + "_" if name in PRISM_KEYWORDS else name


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
