"""Gym worlds: check a `world gym` block, and build its world model from `env.unwrapped.P`.

A gymnasium toy-text environment carries its own transition table,
`P[s][a] = [(prob, next_state, reward, terminated), ...]`. This module turns that table into
the arrays of `WorldModel`; states and actions stay the environment's own integers.

Rules this module fixes (docs/design.md leaves them open; docs/gym-worlds.md repeats them):

- **Merging.** Outcomes of one `(s, a)` that agree on next state, reward and `terminated` are
  one successor slot with their probabilities summed. Outcomes that reach the same state with
  different rewards stay separate slots (slippery CliffWalking reaches its start both by a
  bump, reward -1, and by falling off the cliff, reward -100: only the fall is a cliff move).
  `K` is the largest number of slots of any pair; unused slots have probability 0 and point
  back at `s`. Zero-probability outcomes are dropped.
- **Terminal states.** In toy-text tables `terminated` is a property of a transition. A state
  is terminal when some positive-probability transition that enters it is flagged
  `terminated`: FrozenLake's holes and goal, CliffWalking's goal, Taxi's delivered states.
  Every such state's episode has ended when the agent is in it, which is all the shield needs.
- **Starts.** The states with positive `initial_state_distrib`; failing that, the states that
  `reset` returns over 64 seeds.
- **Options** are the keyword arguments of the environment's constructor (and its registered
  kwargs), typed from the constructor's annotations: `bool` takes `true`/`false`, `int` a whole
  number, `float` any number, `str` a string. `render_mode` is not an option (it is a runtime
  choice). Constructor arguments a spec cannot write (lists, tuples) are not options.
- **Imports.** An id of the form `module:Name` would import `module`, i.e. run code, so it is
  refused unless the caller passes `allow_import=True`; the check comes before any lookup.
  The permission belongs to the one load that gave it and to that one name: the checked
  `world gym` node remembers it (so the compiler and the runtime build that spec's world
  later without asking again), but another spec, even of the same module, must ask anew.

Building an environment is cached (`functools.lru_cache`, keyed by the id and the typed
options): the checker, the compiler and the tests all ask for the same few tables.
"""

from __future__ import annotations

import functools
import importlib
import inspect
import types
import typing
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from shieldlang.errors import DataError, SpecError, diagnostic_at, did_you_mean
from shieldlang.lang.syntax import GymOption, GymWorld, OptionValue, RegionAlgebra, RewardBelowLabel, Span, TileLabel
from shieldlang.worlds.model import WorldModel

#: One problem with a `world gym` block: where, what, and a hint (or None).
Problem = tuple[Span, str, str | None]

#: Action names of the worlds we know, by the class of the unwrapped environment (or a class
#: it derives from). Direction words, so `prefer going north` can find its action by name.
ACTION_NAMES: Mapping[str, tuple[str, ...]] = {
    "FrozenLakeEnv": ("left", "down", "right", "up"),
    "CliffWalkingEnv": ("up", "right", "down", "left"),
    "TaxiEnv": ("south", "north", "east", "west", "pickup", "dropoff"),
}

#: How explanations say each action ("dropping off the passenger"), by environment class, where
#: the action's name alone would read badly in a sentence ("going dropoff").
ACTION_PHRASES: Mapping[str, tuple[str, ...]] = {
    "TaxiEnv": ("going south", "going north", "going east", "going west", "picking up the passenger", "dropping off the passenger"),
}

#: Taxi's four stands, in the order of its passenger-location and destination codes.
_TAXI_STANDS = ("R", "G", "Y", "B")


def _taxi_state_phrases(n_states: int) -> list[str]:
    """Taxi's states in words: "row 3, column 1, passenger in the taxi, destination B"
    (its own encoding: ((row * 5 + col) * 5 + passenger) * 4 + destination)."""
    phrases = []
    for state in range(n_states):
        rest, destination = divmod(state, 4)
        rest, passenger = divmod(rest, 5)
        row, col = divmod(rest, 5)
        where = "passenger in the taxi" if passenger == 4 else f"passenger at {_TAXI_STANDS[passenger]}"
        phrases.append(f"row {row}, column {col}, {where}, destination {_TAXI_STANDS[destination]}")
    return phrases


#: Options whose effect the transition table does not show: a shield built from `P` would be
#: silently wrong for them, so they are refused (name -> value that is refused, reason).
UNMODELLED_OPTIONS: Mapping[tuple[str, str], tuple[OptionValue, str]] = {
    ("TaxiEnv", "fickle_passenger"): (
        True,
        "a fickle passenger changes destination inside `step`, outside the transition table",
    ),
}

#: Constructor arguments that are not world options.
_NOT_OPTIONS = frozenset({"self", "render_mode"})

#: Seeds `reset` is tried with when an environment has no `initial_state_distrib`.
_RESET_SEEDS = 64

_PROBABILITY_SLACK = 1e-9

#: The `world gym` nodes whose `module:Name` id a caller permitted, by `id()` (the node is
#: kept, so its id is not reused). A node is what one load call parsed: permission granted to
#: one spec does not carry to another, nor to another name of the same module.
_PERMITTED_NODES: dict[int, GymWorld] = {}


class GymWorldError(DataError):
    """A problem found while building a gym world: a `DataError` of the one error family (it
    pickles, and a caller outside the checker sees a clean message); the checker turns it into
    a positioned SpecError."""

    def __init__(self, message: str, hint: str | None = None, where: str | None = None, code: str = "gym-world") -> None:
        super().__init__(message, hint, where, code)


# ---------------------------------------------------------------- options


@dataclass(frozen=True)
class OptionSpec:
    """One option an environment accepts: its name, the Python types it takes, its default.

    `types` is None when nothing says what it takes (then any written value goes through).
    """

    name: str
    types: tuple[type, ...] | None
    default: Any = None

    @property
    def kind(self) -> str:
        """How an error names what the option takes: `true or false`, `a number`, ..."""
        if self.types is None:
            return "a value"
        words = []
        for t in self.types:
            if t is bool:
                words.append("true or false")
            elif t is int:
                words.append("a whole number")
            elif t is float:
                words.append("a number")
            elif t is str:
                words.append("a string")
        return " or ".join(dict.fromkeys(words)) or "a value"

    def accepts(self, value: OptionValue) -> bool:
        if self.types is None:
            return True
        if isinstance(value, bool):
            return bool in self.types
        if isinstance(value, int):
            return int in self.types or float in self.types
        if isinstance(value, float):
            return float in self.types
        return isinstance(value, str) and str in self.types

    def convert(self, value: OptionValue) -> OptionValue:
        """An int written for a float option becomes a float; everything else is kept."""
        if self.types is not None and isinstance(value, int) and not isinstance(value, bool):
            if int not in self.types and float in self.types:
                return float(value)
        return value


_SCALARS: Mapping[str, type | None] = {"bool": bool, "int": int, "float": float, "str": str, "None": None}


def _annotation_types(annotation: Any) -> tuple[tuple[type, ...] | None, bool]:
    """The scalar types an annotation allows (None: it says nothing), and whether a spec can
    write a value of it at all (not a list, a tuple, an object)."""
    if annotation is inspect.Parameter.empty or annotation is None or annotation is type(None):
        return None, True
    if isinstance(annotation, str):
        text = annotation.strip()
        if text.startswith("Optional[") and text.endswith("]"):
            text = text[len("Optional[") : -1] + " | None"
        found: list[type] = []
        for part in (p.strip() for p in text.split("|")):
            if part not in _SCALARS:
                return None, False
            t = _SCALARS[part]
            if t is not None:
                found.append(t)
        return tuple(found) or None, True
    if annotation in (bool, int, float, str):
        return (annotation,), True
    origin = typing.get_origin(annotation)
    if origin is typing.Union or origin is types.UnionType:
        found = []
        for arg in typing.get_args(annotation):
            if arg is type(None):
                continue
            if arg not in (bool, int, float, str):
                return None, False
            found.append(arg)
        return tuple(found) or None, True
    return None, False


def _value_types(value: Any) -> tuple[type, ...] | None:
    if isinstance(value, bool):
        return (bool,)
    if isinstance(value, int):
        return (int,)
    if isinstance(value, float):
        return (float,)
    if isinstance(value, str):
        return (str,)
    return None


def _signature_options(creator: Callable[..., Any], registered: Mapping[str, Any]) -> tuple[dict[str, OptionSpec], bool]:
    """The options of a constructor, and whether it also takes arbitrary keywords."""
    options: dict[str, OptionSpec] = {}
    open_ended = False
    try:
        signature = inspect.signature(creator)
    except (TypeError, ValueError):
        signature = None
    if signature is not None:
        for param in signature.parameters.values():
            if param.kind is inspect.Parameter.VAR_KEYWORD:
                open_ended = True
                continue
            if param.kind in (inspect.Parameter.VAR_POSITIONAL, inspect.Parameter.POSITIONAL_ONLY):
                continue
            if param.name in _NOT_OPTIONS:
                continue
            allowed, writable = _annotation_types(param.annotation)
            default = None if param.default is inspect.Parameter.empty else param.default
            if not writable:
                continue  # a list, a tuple, an object: nothing a spec can write
            if allowed is None:
                allowed = _value_types(registered.get(param.name, default))
            options[param.name] = OptionSpec(param.name, allowed, registered.get(param.name, default))
    for name, value in registered.items():
        if name not in options and name not in _NOT_OPTIONS and (open_ended or signature is None):
            options[name] = OptionSpec(name, _value_types(value), value)
    return options, open_ended or signature is None


# ---------------------------------------------------------------- resolving an id


@dataclass(frozen=True)
class EnvTarget:
    """What a `world gym` id names: a registered id, or (with permission) a class in a module."""

    env_id: str
    registered_id: str | None
    creator: Callable[..., Any] | None
    registered_kwargs: Mapping[str, Any]


def _registry() -> Mapping[str, Any]:
    import gymnasium

    return gymnasium.registry


def _split_import(env_id: str) -> tuple[str, str] | None:
    if ":" not in env_id:
        return None
    module, _, name = env_id.partition(":")
    return module.strip(), name.strip()


def resolve_id(env_id: str, allow_import: bool, node: GymWorld | None = None) -> EnvTarget:
    """Find what `env_id` names, importing a module only when permitted: by `allow_import`
    (which then permits `node`, the spec's `world gym` block, for later calls), or by an
    earlier permission of this very `node` for this very id. Raises GymWorldError."""
    split = _split_import(env_id)
    if split is not None:
        module = split[0]
        permitted = node is not None and node.env_id == env_id and _PERMITTED_NODES.get(id(node)) is node
        if not (allow_import or permitted):
            raise GymWorldError(
                f"`{env_id}` would import the module `{module}`; a spec file cannot run code",
                "use a registered environment id, or let the caller allow it "
                "(`--allow-import` on the command line, `allow_import=True` in Python)",
            )
        target = _resolve_permitted(env_id)
        if node is not None and node.env_id == env_id:
            _PERMITTED_NODES[id(node)] = node
        return target
    return _resolve_permitted(env_id)


def _resolve_permitted(env_id: str) -> EnvTarget:
    """`resolve_id` once the import is permitted (callers check that first)."""
    split = _split_import(env_id)
    if split is not None:
        module, name = split
        if not module or not name:
            raise GymWorldError(f"`{env_id}` is not of the form `module:Name`")
        try:
            mod = importlib.import_module(module)
        except Exception as exc:  # any failure of foreign code is the spec's problem
            raise GymWorldError(f"cannot import `{module}`: {type(exc).__name__}: {exc}") from None
        registry = _registry()
        if name in registry:
            spec = registry[name]
            return EnvTarget(env_id, name, _entry_point(spec.entry_point), dict(spec.kwargs))
        creator = getattr(mod, name, None)
        if not callable(creator):
            raise GymWorldError(
                f"`{module}` registers no environment `{name}` and has no class of that name",
                _did_you_mean(name, list(registry) + [n for n in dir(mod) if not n.startswith("_")]),
            )
        return EnvTarget(env_id, None, creator, {})
    registry = _registry()
    if env_id not in registry:
        raise GymWorldError(f"unknown gym environment `{env_id}`", _did_you_mean(env_id, list(registry)))
    spec = registry[env_id]
    return EnvTarget(env_id, env_id, _entry_point(spec.entry_point), dict(spec.kwargs))


def _entry_point(entry_point: Any) -> Callable[..., Any] | None:
    """The constructor behind a registered id (importing the installed package that holds it)."""
    if callable(entry_point):
        return typing.cast(Callable[..., Any], entry_point)
    if isinstance(entry_point, str):
        from gymnasium.envs.registration import load_env_creator

        try:
            return typing.cast(Callable[..., Any], load_env_creator(entry_point))
        except Exception:
            return None  # reported when the environment is built
    return None


def _did_you_mean(word: str, candidates: Sequence[str]) -> str | None:
    return did_you_mean(word, candidates)


# ---------------------------------------------------------------- the transition table


@dataclass(frozen=True, eq=False)
class GymTable:
    """The arrays read from one environment's `P`, before any label of a spec is applied.

    `class_names` is the environment's class and its bases (what `ACTION_NAMES` and
    `UNMODELLED_OPTIONS` are keyed by); `terminated` the flag of each slot (False in padding);
    `desc` the map as a 2-D array of one-letter strings, or None; `state_desc` its letter per
    state when it has one per state; `shape` (rows, cols) when the states form a grid.
    """

    env_id: str
    class_names: tuple[str, ...]
    next_state: np.ndarray
    probability: np.ndarray
    reward: np.ndarray
    terminated: np.ndarray
    terminal: np.ndarray
    start: np.ndarray
    action_names: tuple[str, ...]
    desc: np.ndarray | None
    state_desc: np.ndarray | None
    shape: tuple[int, int] | None

    @property
    def n_states(self) -> int:
        return int(self.next_state.shape[0])


def _options_key(options: Mapping[str, OptionValue]) -> tuple[tuple[str, str, OptionValue], ...]:
    """A hashable key that keeps `True` and `1` apart (they hash alike)."""
    return tuple(sorted((name, type(value).__name__, value) for name, value in options.items()))


@functools.lru_cache(maxsize=64)
def _cached_table(env_id: str, key: tuple[tuple[str, str, OptionValue], ...]) -> GymTable:
    options = {name: value for name, _, value in key}
    target = _resolve_permitted(env_id)  # every caller asked `resolve_id` first
    env = construct_env(target, options)
    try:
        return table_from_env(env_id, env.unwrapped)
    finally:
        try:
            env.close()
        except Exception:
            pass


def construct_env(target: EnvTarget, options: Mapping[str, OptionValue], **runtime: Any) -> Any:
    """Build the environment of `target` with `options`; foreign failures become GymWorldError."""
    import gymnasium

    try:
        if target.registered_id is not None:
            kwargs: dict[str, Any] = {**runtime, **options}
            return gymnasium.make(target.registered_id, disable_env_checker=True, **kwargs)
        assert target.creator is not None
        kwargs = dict(options)
        if runtime.get("render_mode") is not None:
            kwargs["render_mode"] = runtime["render_mode"]
        env = target.creator(**kwargs)
        if runtime.get("max_episode_steps") is not None:
            env = gymnasium.wrappers.TimeLimit(env, max_episode_steps=int(runtime["max_episode_steps"]))
        return env
    except GymWorldError:
        raise
    except Exception as exc:
        shown = ", ".join(f"{k}={v!r}" for k, v in options.items())
        raise GymWorldError(
            f"cannot build `{target.env_id}`" + (f" with {shown}" if shown else "") + f": {type(exc).__name__}: {exc}"
        ) from None


def gym_table(env_id: str, options: Mapping[str, OptionValue] | None = None, *, allow_import: bool = False) -> GymTable:
    """The transition table of `env_id` built with `options` (cached). Raises GymWorldError."""
    options = dict(options or {})
    resolve_id(env_id, allow_import)  # refuses an import before the cache could attempt one
    return _cached_table(env_id, _options_key(options))


def table_from_env(env_id: str, env: Any) -> GymTable:
    """Read `env.P` into padded `[S, A, K]` arrays (see the module docstring for the rules)."""
    from gymnasium import spaces

    P = getattr(env, "P", None)
    if not isinstance(P, Mapping) and not isinstance(P, Sequence):
        raise GymWorldError(
            f"`{env_id}` has no transition table (`env.unwrapped.P`)",
            "only worlds that list their transitions (FrozenLake, CliffWalking, Taxi, ...) can be shielded",
        )
    obs, act = getattr(env, "observation_space", None), getattr(env, "action_space", None)
    if not isinstance(obs, spaces.Discrete) or not isinstance(act, spaces.Discrete):
        raise GymWorldError(f"`{env_id}` does not have discrete states and actions")
    if int(obs.start) != 0 or int(act.start) != 0:
        raise GymWorldError(f"`{env_id}` numbers its states or actions from a start other than 0")
    n_states, n_actions = int(obs.n), int(act.n)

    rows: list[tuple[int, int, float, int, float, bool]] = []
    for s in range(n_states):
        try:
            entry = P[s]
        except (KeyError, IndexError):
            raise GymWorldError(f"the transition table of `{env_id}` has no row for state {s}") from None
        for a in range(n_actions):
            try:
                outcomes = entry[a]
            except (KeyError, IndexError):
                raise GymWorldError(f"the transition table of `{env_id}` has no entry for state {s}, action {a}") from None
            if len(outcomes) == 0:
                raise GymWorldError(f"the transition table of `{env_id}` lists no outcome for state {s}, action {a}")
            for outcome in outcomes:
                prob, nxt, reward, terminated = outcome[:4]
                rows.append((s, a, float(prob), int(nxt), float(reward), bool(terminated)))

    s_arr = np.fromiter((r[0] for r in rows), dtype=np.int64, count=len(rows))
    a_arr = np.fromiter((r[1] for r in rows), dtype=np.int64, count=len(rows))
    p_arr = np.fromiter((r[2] for r in rows), dtype=np.float64, count=len(rows))
    n_arr = np.fromiter((r[3] for r in rows), dtype=np.int64, count=len(rows))
    r_arr = np.fromiter((r[4] for r in rows), dtype=np.float64, count=len(rows))
    t_arr = np.fromiter((r[5] for r in rows), dtype=bool, count=len(rows))
    next_state, probability, reward, terminated = pad_transitions(env_id, n_states, n_actions, s_arr, a_arr, p_arr, n_arr, r_arr, t_arr)

    terminal = np.zeros(n_states, dtype=bool)
    terminal[next_state[terminated & (probability > 0)]] = True

    desc, state_desc, shape = _layout(env, n_states)
    known = next((ACTION_NAMES[c.__name__] for c in type(env).__mro__ if c.__name__ in ACTION_NAMES), None)
    action_names = known if known is not None and len(known) == n_actions else _generic_action_names(env, n_actions)
    return GymTable(
        env_id=env_id,
        class_names=tuple(c.__name__ for c in type(env).__mro__),
        next_state=next_state,
        probability=probability,
        reward=reward,
        terminated=terminated,
        terminal=terminal,
        start=_start_states(env, n_states),
        action_names=action_names,
        desc=desc,
        state_desc=state_desc,
        shape=shape,
    )


def pad_transitions(
    env_id: str,
    n_states: int,
    n_actions: int,
    s: np.ndarray,
    a: np.ndarray,
    p: np.ndarray,
    nxt: np.ndarray,
    r: np.ndarray,
    t: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Flat outcomes -> `[S, A, K]` slots: identical outcomes summed, first-listed order kept."""
    if (p < 0).any() or not np.isfinite(p).all():
        i = int(np.flatnonzero((p < 0) | ~np.isfinite(p))[0])
        raise GymWorldError(f"the transition table of `{env_id}` gives state {s[i]}, action {a[i]} the probability {p[i]}")
    bad_next = (nxt < 0) | (nxt >= n_states)
    if bad_next.any():
        i = int(np.flatnonzero(bad_next)[0])
        raise GymWorldError(f"the transition table of `{env_id}` sends state {s[i]}, action {a[i]} to state {nxt[i]}, which does not exist")
    pair = s * n_actions + a
    totals = np.bincount(pair, weights=p, minlength=n_states * n_actions)
    off = np.abs(totals - 1.0) > _PROBABILITY_SLACK
    if off.any():
        i = int(np.flatnonzero(off)[0])
        raise GymWorldError(
            f"the probabilities of state {i // n_actions}, action {i % n_actions} in `{env_id}` sum to {totals[i]:.6g}, not 1"
        )

    keep = p > 0
    order = np.arange(p.size)[keep]
    pair, p, nxt, r, t = pair[keep], p[keep], nxt[keep], r[keep], t[keep]
    # Group identical outcomes of a pair: sort by (pair, next, reward, terminated).
    sort = np.lexsort((order, t, r, nxt, pair))
    pair_s, nxt_s, r_s, t_s = pair[sort], nxt[sort], r[sort], t[sort]
    new_group = np.ones(sort.size, dtype=bool)
    new_group[1:] = (pair_s[1:] != pair_s[:-1]) | (nxt_s[1:] != nxt_s[:-1]) | (r_s[1:] != r_s[:-1]) | (t_s[1:] != t_s[:-1])
    starts = np.flatnonzero(new_group)
    g_prob = np.add.reduceat(p[sort], starts) if starts.size else np.zeros(0)
    g_pair, g_next, g_rew, g_term = pair_s[starts], nxt_s[starts], r_s[starts], t_s[starts]
    g_first = order[sort][starts]  # lexsort put the earliest-listed outcome first in its group
    # Slots in the order the table first lists each outcome.
    by_listing = np.lexsort((g_first, g_pair))
    g_pair, g_next, g_rew, g_term, g_prob = (x[by_listing] for x in (g_pair, g_next, g_rew, g_term, g_prob))
    counts = np.bincount(g_pair, minlength=n_states * n_actions)
    k_max = max(int(counts.max()) if counts.size else 1, 1)
    first_of_pair = np.cumsum(counts) - counts
    slot = np.arange(g_pair.size) - np.repeat(first_of_pair, counts)

    here = np.repeat(np.arange(n_states, dtype=np.int32), n_actions * k_max).reshape(n_states, n_actions, k_max)
    next_state = here.copy()
    probability = np.zeros((n_states, n_actions, k_max), dtype=np.float64)
    reward = np.zeros((n_states, n_actions, k_max), dtype=np.float64)
    terminated = np.zeros((n_states, n_actions, k_max), dtype=bool)
    gs: np.ndarray = g_pair // n_actions  # annotated: the unpacking above types every array as the union of theirs
    ga: np.ndarray = g_pair % n_actions
    next_state[gs, ga, slot] = g_next
    probability[gs, ga, slot] = g_prob
    reward[gs, ga, slot] = g_rew
    terminated[gs, ga, slot] = g_term
    return next_state, probability, reward, terminated


def _layout(env: Any, n_states: int) -> tuple[np.ndarray | None, np.ndarray | None, tuple[int, int] | None]:
    """The map (one-letter strings), the letter of each state if the map has one per state, and
    the grid shape if the states form one."""
    desc = getattr(env, "desc", None)
    letters: np.ndarray | None = None
    if desc is not None:
        try:
            raw = np.asarray(desc)
            if raw.dtype.kind == "S":
                letters = np.char.decode(raw.astype("S1"), "ascii", errors="replace").astype("<U1")
            else:
                letters = raw.astype("<U1")
            if letters.ndim != 2:
                letters = None
        except (TypeError, ValueError, UnicodeError):
            letters = None
    state_desc = letters.reshape(-1) if letters is not None and letters.size == n_states else None
    shape: tuple[int, int] | None = None
    if state_desc is not None and letters is not None:
        shape = (int(letters.shape[0]), int(letters.shape[1]))
    else:
        grid = getattr(env, "shape", None)
        if isinstance(grid, tuple) and len(grid) == 2 and all(isinstance(x, (int, np.integer)) for x in grid):
            if int(grid[0]) * int(grid[1]) == n_states:
                shape = (int(grid[0]), int(grid[1]))
    return letters, state_desc, shape


def _start_states(env: Any, n_states: int) -> np.ndarray:
    distribution = getattr(env, "initial_state_distrib", None)
    if distribution is not None:
        dist = np.asarray(distribution, dtype=np.float64).reshape(-1)
        if dist.size == n_states and (dist > 0).any():
            return np.flatnonzero(dist > 0).astype(np.int64)
    seen: set[int] = set()
    for seed in range(_RESET_SEEDS):
        try:
            obs, _ = env.reset(seed=seed)
        except Exception as exc:
            raise GymWorldError(f"`reset` of the environment failed: {type(exc).__name__}: {exc}") from None
        seen.add(int(obs))
    return np.array(sorted(seen), dtype=np.int64)


def _generic_action_names(env: Any, n_actions: int) -> tuple[str, ...]:
    meanings = getattr(env, "get_action_meanings", None)
    if callable(meanings):
        try:
            names = tuple(str(m).lower() for m in meanings())
            if len(names) == n_actions:
                return names
        except Exception:
            pass
    return tuple(f"action {a}" for a in range(n_actions))


# ---------------------------------------------------------------- checking a world gym block


def world_options(node: GymWorld) -> dict[str, OptionValue]:
    """The options a `world gym` block writes, in order (the first one counts if repeated)."""
    options: dict[str, OptionValue] = {}
    for item in node.items:
        if isinstance(item, GymOption):
            options.setdefault(item.name, item.value)
    return options


def validate_gym_world(node: GymWorld, *, allow_import: bool = False) -> list[Problem]:
    """Every problem with a `world gym` block, as (span, message, hint); empty when it is good.

    The checker turns each into a positioned error. Nothing is imported for a `module:Name` id
    unless `allow_import`. Repeated options and labels are the checker's to report (it does,
    with the name's own span); here the first of each counts.
    """
    problems: list[Problem] = []
    try:
        target = resolve_id(node.env_id, allow_import, node)
    except GymWorldError as exc:
        problems.append((node.span, exc.message, exc.hint))
        return problems

    options, option_problems = _typed_options(node, target)
    problems.extend(option_problems)
    if option_problems:
        return problems

    try:
        table = _cached_table(node.env_id, _options_key(options))
    except GymWorldError as exc:
        problems.append((node.span, exc.message, exc.hint))
        return problems

    for item in node.items:
        if isinstance(item, GymOption):
            refused = next((UNMODELLED_OPTIONS[(c, item.name)] for c in table.class_names if (c, item.name) in UNMODELLED_OPTIONS), None)
            if refused is not None and options.get(item.name) == refused[0]:
                problems.append(
                    (
                        item.span,
                        f"option `{item.name} {_show(refused[0])}` is not in the transition table: {refused[1]}",
                        "a shield built from the table would be wrong for it; leave the option off",
                    )
                )
        if isinstance(item, TileLabel):
            problems.extend(_tile_problems(item, table, node.env_id))
    return problems


def _typed_options(node: GymWorld, target: EnvTarget) -> tuple[dict[str, OptionValue], list[Problem]]:
    """The written options converted to their types, and the problems with them."""
    if target.creator is None:
        known: dict[str, OptionSpec] = {k: OptionSpec(k, _value_types(v), v) for k, v in target.registered_kwargs.items()}
        open_ended = True
    else:
        known, open_ended = _signature_options(target.creator, target.registered_kwargs)
    problems: list[Problem] = []
    options: dict[str, OptionValue] = {}
    seen: dict[str, GymOption] = {}
    for item in node.items:
        if not isinstance(item, GymOption):
            continue
        if item.name in seen:
            continue  # the checker reports repeated options and labels
        seen[item.name] = item
        if item.name == "render_mode":
            problems.append((item.span, "`render_mode` is not a world option", "pass `render_mode` to `make_env` instead"))
            continue
        option = known.get(item.name)
        if option is None:
            if open_ended:
                options[item.name] = item.value
                continue
            names = sorted(known)
            hint = _did_you_mean(item.name, names)
            if hint is None:
                hint = ("its options are " + ", ".join(f"`{n}`" for n in names)) if names else f"`{node.env_id}` takes no options"
            problems.append((item.span, f"`{node.env_id}` has no option `{item.name}`", hint))
            continue
        if not option.accepts(item.value):
            problems.append(
                (
                    item.span,
                    f"option `{item.name}` takes {option.kind}, not {_show(item.value)}",
                    f"for example `option {item.name} {_show(option.default)}`" if option.default is not None else None,
                )
            )
            continue
        options[item.name] = option.convert(item.value)
    return options, problems


def _show(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    return repr(value)


def _tile_problems(item: TileLabel, table: GymTable, env_id: str) -> list[Problem]:
    if table.desc is None:
        return [(item.span, f"`{env_id}` has no map, so `tile` labels nothing", "label its transitions with `reward below N` instead")]
    if table.state_desc is None:
        return [
            (
                item.span,
                f"the map of `{env_id}` does not give one letter per state, so `tile` labels nothing",
                "label its transitions with `reward below N` instead",
            )
        ]
    if len(item.tile) != 1:
        return [(item.span, f'a tile is one letter, not "{item.tile}"', None)]
    letters = sorted(set(table.state_desc.tolist()))
    if item.tile not in letters:
        hint = "its map has the letters " + ", ".join(f'"{c}"' for c in letters)
        if item.tile.upper() in letters:
            hint = f'did you mean "{item.tile.upper()}"?'
        return [(item.span, f'the map of `{env_id}` has no tile "{item.tile}"', hint)]
    return []


# ---------------------------------------------------------------- the world model


def problems_to_error(spec: Any, problems: list[Problem]) -> SpecError:
    return SpecError([diagnostic_at(spec.source, spec.filename, span, message, hint, code="gym-world") for span, message, hint in problems])


def load_table(spec: Any, *, allow_import: bool = False) -> tuple[GymTable, GymWorld]:
    """The checked table of a spec whose world is a `GymWorld`; SpecError if the block is wrong."""
    node = spec.world
    if not isinstance(node, GymWorld):
        raise TypeError("load_table needs a spec whose world is a `world gym` block")
    problems = validate_gym_world(node, allow_import=allow_import)
    if problems:
        raise problems_to_error(spec, problems)
    options = resolved_options(node, allow_import)
    try:
        return _cached_table(node.env_id, _options_key(options)), node
    except GymWorldError as exc:  # pragma: no cover - validate_gym_world built the same table
        raise problems_to_error(spec, [(node.span, exc.message, exc.hint)]) from None


def resolved_options(node: GymWorld, allow_import: bool) -> dict[str, OptionValue]:
    target = resolve_id(node.env_id, allow_import, node)
    options, _ = _typed_options(node, target)
    return options


def gym_world_model(spec: Any, *, allow_import: bool = False) -> WorldModel:
    """The world model of a spec whose `.world` is a `GymWorld`, from the env's own table.

    `state_labels` holds one mask per `tile` label, `transition_labels` one per
    `reward below N` label (slots whose reward is strictly below N). Raises SpecError when
    the block does not check (the checker normally caught that already).
    """
    table, node = load_table(spec, allow_import=allow_import)
    state_labels: dict[str, np.ndarray] = {}
    transition_labels: dict[str, np.ndarray] = {}
    used = table.probability > 0
    for item in node.items:
        if item.name in state_labels or item.name in transition_labels:
            continue  # a repeated label: the checker reports it; the first counts
        if isinstance(item, TileLabel) and table.state_desc is not None:
            state_labels[item.name] = table.state_desc == item.tile
        elif isinstance(item, RewardBelowLabel):
            transition_labels[item.name] = used & (table.reward < float(item.threshold))
    n_states, n_actions = table.next_state.shape[:2]
    definitions = [item for item in node.items if isinstance(item, RegionAlgebra)]
    if definitions:  # `region NAME = EXPR` over the state labels (names resolved by the checker)
        from shieldlang.lang.region_algebra import resolve

        empty = np.zeros(n_states, dtype=bool)
        named = {name for d in definitions for name in _region_names(d)}
        base = {name: state_labels.get(name, empty) for name in named} | state_labels
        state_labels.update(resolve(definitions, base))
    return WorldModel(
        next_state=table.next_state,
        probability=table.probability,
        reward=table.reward,
        terminal=table.terminal.copy(),
        start=table.start.copy(),
        action_names=table.action_names,
        state_labels=state_labels,
        transition_labels=transition_labels,
        bump=np.zeros((n_states, n_actions), dtype=bool),
        shape=table.shape,
        description=_description(node, table.shape),
        display=_phrases(table),
    )


def _region_names(definition: RegionAlgebra) -> list[str]:
    from shieldlang.lang.region_algebra import names

    return [used.name for used in names(definition.expr)]


def _phrases(table: GymTable) -> dict[str, Any]:
    """`action_phrases` and `state_phrases` for the artifact's meta, for worlds we know
    (explanations then say "dropping off the passenger at row 3, column 1, ...")."""
    phrases: dict[str, Any] = {}
    known = next((ACTION_PHRASES[c] for c in table.class_names if c in ACTION_PHRASES), None)
    if known is not None and len(known) == table.next_state.shape[1]:
        phrases["action_phrases"] = list(known)
    if "TaxiEnv" in table.class_names and table.n_states == 500:
        phrases["state_phrases"] = _taxi_state_phrases(table.n_states)
    return phrases


def _description(node: GymWorld, shape: tuple[int, int] | None) -> dict[str, Any]:
    """The `world` entry of an artifact's meta: kind, id, the options as written, and the
    rows and columns when the states form a grid."""
    options = {item.name: item.value for item in node.items if isinstance(item, GymOption)}
    description: dict[str, Any] = {"kind": "gym", "id": node.env_id, "options": options}
    if shape is not None:
        description["rows"], description["cols"] = shape
    return description
