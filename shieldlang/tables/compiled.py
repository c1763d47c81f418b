"""The compiled tables: everything the runtime shield needs, and nothing of the spec text.

This is the contract between the compiler (which fills it), the artifact (which stores it) and
the runtime (which reads it). See docs/design.md, "The compiled artifact".

`Meta` is the typed form of the artifact's JSON `meta`: every field is checked once, in
`Meta.from_json`, so the runtime and `show` read typed attributes and never guess. A bad field
is a `DataError` that names it (`meta `consequences` must be a list of strings, not int`).
"""

from __future__ import annotations

import dataclasses
import math
import weakref
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np

from shieldlang.errors import DataError
from shieldlang.tables.joint import AGENTS_KEY, AgentLayout, agent_configs
from shieldlang.tables.product_map import ProductMap
from shieldlang.worlds.graph import FORCED_NEVER as FORCED_NEVER  # -1: winning, nothing forced

#: The format this version writes: `shieldlang/2` added the product map of specs with history;
#: `shieldlang/3` stores the same tables compactly encoded (tables/artifact.py says how).
FORMAT = "shieldlang/3"

#: The formats this version reads.
READ_FORMATS: tuple[str, ...] = ("shieldlang/1", "shieldlang/2", "shieldlang/3")

#: `violation` value of a pair that breaks no rule itself but leaves the winning region.
LEAVES_WINNING = -2
NO_VIOLATION = -1

#: `forced_in` of a state outside the winning region only through a probabilistic rule: a
#: violation is risked there, never forced.
RISK_ONLY = -2

#: The explanation kinds a spec's `explanations` block sets.
TEMPLATE_KINDS: tuple[str, ...] = ("unsafe", "preferred", "blocked")

#: How deep a free-form JSON value (gym options, unknown keys) may nest.
MAX_JSON_DEPTH = 16

CHECKSUM_KEY = "tables_sha256"
HMAC_KEY = "tables_hmac"


def _empty() -> Mapping[str, Any]:
    return MappingProxyType({})


@dataclass(frozen=True)
class WorldMeta:
    """Which world the tables were compiled for: a grid (`rows`, `cols`) or a gym environment
    (`id`, `options`, and `rows`, `cols` when it has a map)."""

    kind: str
    rows: int | None = None
    cols: int | None = None
    id: str | None = None
    options: Mapping[str, Any] = field(default_factory=dict)

    @property
    def shape(self) -> tuple[int, int] | None:
        if self.rows is None or self.cols is None:
            return None
        return self.rows, self.cols

    def describe(self) -> str:
        """ "5 x 6 grid", "gym `FrozenLake-v1`": how messages name the world."""
        if self.kind == "grid":
            return f"{self.rows} x {self.cols} grid"
        if self.kind == "gym":
            return f"gym `{self.id}`"
        if self.kind == "prism":
            return f"PRISM model `{self.id}`"
        return f"`{self.kind}`"

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"kind": self.kind}
        if self.kind == "gym" or self.id is not None:
            out["id"] = self.id
            out["options"] = dict(self.options)
        if self.rows is not None or self.kind == "grid":
            out["rows"], out["cols"] = self.rows, self.cols
        return out

    @classmethod
    def from_json(cls, value: Any, where: str | None = None) -> WorldMeta:
        reader = _Reader(value, "world", where)
        kind = reader.string("kind")
        if kind is None or not kind:
            raise reader.error("kind", "must name the world's kind (`grid` or `gym`)")
        rows, cols = reader.count("rows"), reader.count("cols")
        if (rows is None) != (cols is None):
            raise reader.error("rows", "and `cols` come together")
        if kind == "grid" and rows is None:
            raise reader.error("rows", "is missing: a grid world has rows and columns")
        options = reader.plain("options")
        if options is not None and not isinstance(options, dict):
            raise reader.error("options", f"must be an object, not {_type(options)}")
        world_id = reader.string("id")
        if kind == "gym" and world_id is None:
            raise reader.error("id", "is missing: a gym world names its environment")
        reader.done(("kind", "rows", "cols", "id", "options"))
        return cls(kind, rows, cols, world_id, MappingProxyType(dict(options or {})))


@dataclass(frozen=True)
class Templates:
    """The explanation templates the spec set; None where it kept the default."""

    unsafe: str | None = None
    preferred: str | None = None
    blocked: str | None = None

    def items(self) -> Iterator[tuple[str, str]]:
        for kind in TEMPLATE_KINDS:
            text = getattr(self, kind)
            if text is not None:
                yield kind, text

    def to_json(self) -> dict[str, str]:
        return dict(self.items())

    @classmethod
    def from_json(cls, value: Any, where: str | None = None) -> Templates:
        if value is None:
            return cls()
        if not isinstance(value, dict):
            raise DataError(f"meta `templates` must map unsafe/preferred/blocked to text, not {_type(value)}", _RECOMPILE, where)
        for key, text in value.items():
            if key not in TEMPLATE_KINDS:
                raise DataError(f"meta `templates` has an unknown kind {key!r}", "kinds: unsafe, preferred, blocked", where)
            if not isinstance(text, str):
                raise DataError(f"meta `templates.{key}` must be a string, not {_type(text)}", _RECOMPILE, where)
        return cls(**value)


@dataclass(frozen=True, eq=False)
class Meta(Mapping[str, Any]):
    """The typed `meta` of compiled tables (docs/compiling.md, "The artifact").

    format              "shieldlang/2" (or "shieldlang/1" for an artifact written before history)
    name                the spec's `shield` name
    spec_sha256         SHA-256 of the spec's text (which text it came from)
    spec_blocks         per block ("world", "safety", "preferences", "explanations"), a SHA-256
                        of what the tables depend on: comments, layout and rewards are not in it
    world               `WorldMeta`
    actions             action names, in index order
    lookahead           None (full safety) or 1
    safety_rules        canonical text of each safety rule (what `Decision.rule` indexes)
    consequences        one phrase per safety rule; `{cell}` is the violation state's name
    winning_consequence the phrase of `violation == -2`
    preference_rules    canonical text of each preference rule
    preference_phrases  the words `{preference}` renders ("avoiding obstacles clockwise")
    templates           `Templates`
    start               the start states
    cells               for worlds with rows: one string per row of `.`, `#`, `G`, `S`
    labels              user labels (the human, a hole) -> their states
    regions             named regions -> their states
    tables_sha256       checksum of the stored file (docs/compiling.md: what it protects)
    tables_hmac         HMAC-SHA256 with the signer's key, when signed
    extra               keys this version does not know, kept as they are

    A `Mapping` too (`meta["actions"]` gives the JSON value), for code written against the
    plain-dict meta; shieldlang itself reads the attributes.
    """

    format: str = FORMAT
    name: str | None = None
    spec_sha256: str | None = None
    spec_blocks: Mapping[str, str] = field(default_factory=_empty)
    world: WorldMeta | None = None
    actions: tuple[str, ...] | None = None
    lookahead: int | None = None
    safety_rules: tuple[str, ...] = ()
    consequences: tuple[str, ...] = ()
    winning_consequence: str | None = None
    preference_rules: tuple[str, ...] = ()
    preference_phrases: tuple[str, ...] = ()
    templates: Templates = field(default_factory=Templates)
    start: tuple[int, ...] = ()
    cells: tuple[str, ...] | None = None
    labels: Mapping[str, tuple[int, ...]] = field(default_factory=_empty)
    regions: Mapping[str, tuple[int, ...]] = field(default_factory=_empty)
    tables_sha256: str | None = None
    tables_hmac: str | None = None
    extra: Mapping[str, Any] = field(default_factory=_empty)
    _json: dict[str, Any] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_json", self._build_json())

    # ------------------------------------------------------------ JSON

    def to_json(self) -> dict[str, Any]:
        """The JSON object stored in the artifact (a fresh dict each call)."""
        return _copy_json(self._json)

    def _build_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "format": self.format,
            "name": self.name,
            "spec_sha256": self.spec_sha256,
            "spec_blocks": dict(self.spec_blocks),
            "world": self.world.to_json() if self.world is not None else None,
            "actions": list(self.actions) if self.actions is not None else None,
            "lookahead": self.lookahead,
            "safety_rules": list(self.safety_rules),
            "consequences": list(self.consequences),
            "winning_consequence": self.winning_consequence,
            "preference_rules": list(self.preference_rules),
            "preference_phrases": list(self.preference_phrases),
            "templates": self.templates.to_json(),
            "start": list(self.start),
        }
        if self.cells is not None:
            out["cells"] = list(self.cells)
        out["labels"] = {name: list(states) for name, states in self.labels.items()}
        out["regions"] = {name: list(states) for name, states in self.regions.items()}
        for key in (CHECKSUM_KEY, HMAC_KEY):
            if getattr(self, key) is not None:
                out[key] = getattr(self, key)
        for key, value in self.extra.items():
            out.setdefault(key, value)
        return out

    @classmethod
    def from_json(cls, value: Any, where: str | None = None, *, complete: bool = False) -> Meta:
        """Check every field of a JSON meta and build the typed form. `complete=True` (an
        artifact) also requires what the compiler always writes: format, name, world, actions
        and the checksum, and one consequence per safety rule."""
        if isinstance(value, Meta):
            return value
        reader = _Reader(value, None, where)
        fmt = reader.string("format")
        if complete and fmt not in READ_FORMATS:
            found = f"`{fmt}`" if fmt is not None else "none"
            raise DataError(
                f"unsupported artifact format {found}; this shieldlang reads {_formats()}",
                "compile the spec again with this version of shieldlang",
                where,
            )
        raw_world = reader.raw("world")
        world = WorldMeta.from_json(raw_world, where) if raw_world is not None else None
        meta = cls(
            format=fmt if fmt is not None else FORMAT,
            name=reader.string("name"),
            spec_sha256=reader.string("spec_sha256"),
            spec_blocks=MappingProxyType(reader.mapping("spec_blocks", "text")),
            world=world,
            actions=reader.strings("actions"),
            lookahead=reader.count("lookahead"),
            safety_rules=reader.strings("safety_rules") or (),
            consequences=reader.strings("consequences") or (),
            winning_consequence=reader.string("winning_consequence"),
            preference_rules=reader.strings("preference_rules") or (),
            preference_phrases=reader.strings("preference_phrases") or (),
            templates=Templates.from_json(reader.raw("templates"), where),
            start=reader.counts("start") or (),
            cells=reader.strings("cells"),
            labels=MappingProxyType(reader.mapping("labels", "states")),
            regions=MappingProxyType(reader.mapping("regions", "states")),
            tables_sha256=reader.string(CHECKSUM_KEY),
            tables_hmac=reader.string(HMAC_KEY),
            extra=MappingProxyType(reader.rest()),
        )
        if complete:
            meta._check_complete(where)
        return meta

    def _check_complete(self, where: str | None) -> None:
        for name in ("name", "world", "actions", CHECKSUM_KEY):
            if getattr(self, name) is None:
                raise DataError(f"meta `{name}` is missing", _RECOMPILE, where)
        if len(self.consequences) != len(self.safety_rules):
            raise DataError(
                f"meta `consequences` has {len(self.consequences)} phrases for {len(self.safety_rules)} safety rules",
                _RECOMPILE,
                where,
            )
        if self.preference_phrases and len(self.preference_phrases) != len(self.preference_rules):
            raise DataError(
                f"meta `preference_phrases` has {len(self.preference_phrases)} phrases for {len(self.preference_rules)} preference rules",
                _RECOMPILE,
                where,
            )

    def check_sizes(self, n_states: int, n_actions: int, where: str | None = None, *, n_world_states: int | None = None) -> None:
        """Refuse a meta that does not fit tables of `n_states` x `n_actions`; for tables over a
        product (`n_world_states` given), the world's own states are what the grid must fit,
        and the labels and regions name world states."""
        if self.actions is not None and len(self.actions) != n_actions:
            raise DataError(f"meta `actions` names {len(self.actions)} actions but the tables have {n_actions}", _RECOMPILE, where)
        shape = self.world.shape if self.world is not None else None
        world_states = n_states if n_world_states is None else n_world_states
        # A grid with moving agents has one copy of its cells per agent configuration.
        copies = agent_configs(self.extra.get(AGENTS_KEY))
        if shape is not None and shape[0] * shape[1] * copies != world_states:
            what = "tables have" if n_world_states is None else "product's world has"
            raise DataError(
                f"meta `world` says {shape[0]} x {shape[1]} but the {what} {world_states} states",
                _RECOMPILE,
                where,
            )
        if self.cells is not None:
            if shape is None or len(self.cells) != shape[0] or any(len(row) != shape[1] for row in self.cells):
                raise DataError("meta `cells` does not have one string per row of the world", _RECOMPILE, where)
            if any(set(row) - set(".#GS") for row in self.cells):
                raise DataError("meta `cells` holds a letter other than . # G S", _RECOMPILE, where)
        _check_states("start", self.start, max(n_states, world_states), where)
        for name, states in self.labels.items():
            _check_states(f"labels.{name}", states, world_states, where)
        for region, states in self.regions.items():
            _check_states(f"regions.{region}", states, world_states, where)

    # ------------------------------------------------------------ reading

    @property
    def shape(self) -> tuple[int, int] | None:
        return self.world.shape if self.world is not None else None

    def replace(self, **changes: Any) -> Meta:
        return dataclasses.replace(self, **changes)

    def __getitem__(self, key: str) -> Any:
        return _copy_json(self._json[key])

    def __iter__(self) -> Iterator[str]:
        return iter(self._json)

    def __len__(self) -> int:
        return len(self._json)

    def __eq__(self, other: object) -> bool:
        if isinstance(other, Meta):
            return self._json == other._json
        if isinstance(other, Mapping):
            return self._json == dict(other)
        return NotImplemented

    __hash__ = None  # type: ignore[assignment]


@dataclass(frozen=True, eq=False)
class CompiledTables:
    """The arrays of docs/design.md, plus `violation_state`.

    safe             bool  [S, A]  the safe actions of each state
    winning          bool  [S]     the state is in the winning region
    preferred        int16 [S]     the preferred action, -1 none
    preference_rule  int16 [S]     index of the preference rule that chose it, -1 none
    violation        int16 [S, A]  first safety rule the pair violates; -1 none; -2 only
                                   "leaves the winning region"
    violation_state  int32 [S, A]  the state where that violation happens (the bad successor;
                                   `s` itself for forbidden moves); -1 none. Explanations name it.
    terminal         bool  [S]     terminal states
    meta             Meta          (a plain dict is accepted and checked into one)

    The witnesses of explanations (docs/explanations.md); None in tables written before them:
    forced_in        int32 [S]     -1 winning, 0 bad, k: a violation can be forced within k
                                   moves; -2 outside the winning region only through a
                                   probabilistic rule's risk
    witness_action   int16 [S]     where forced_in >= 1, the robot's move that survives
                                   longest; -1 elsewhere
    witness_next     int32 [S]     the successor of that move the world picks (where the
                                   violation happens when forced_in is 1); -1 elsewhere

    product          ProductMap    for a spec with history, S is the number of product states and
                                   this maps them to world and monitor states (product_map.py)
    """

    safe: np.ndarray
    winning: np.ndarray
    preferred: np.ndarray
    preference_rule: np.ndarray
    violation: np.ndarray
    violation_state: np.ndarray
    terminal: np.ndarray
    meta: Meta = field(default_factory=Meta)
    forced_in: np.ndarray | None = None
    witness_action: np.ndarray | None = None
    witness_next: np.ndarray | None = None
    #: Specs with history (v2): the product states' world and monitor states; None otherwise,
    #: and then the states are the world's own.
    product: ProductMap | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.meta, Meta):
            if not isinstance(self.meta, Mapping):
                raise DataError(f"tables.meta must be a Meta or a dict, got {type(self.meta).__name__}")
            object.__setattr__(self, "meta", Meta.from_json(dict(self.meta)))

    @property
    def has_witnesses(self) -> bool:
        """The tables carry `forced_in` and the witness moves (tables compiled since they exist)."""
        return self.forced_in is not None and self.witness_action is not None and self.witness_next is not None

    @property
    def n_states(self) -> int:
        return int(self.safe.shape[0])

    @property
    def n_actions(self) -> int:
        return int(self.safe.shape[1])

    @property
    def shape(self) -> tuple[int, int] | None:
        """(rows, cols) when the world has them and they fit the tables."""
        shape = self.meta.shape
        if shape is not None and shape[0] * shape[1] == self.n_states:
            return shape
        return None

    @property
    def agents(self) -> AgentLayout | None:
        """Where the agents are in each world state, for a grid with moving agents (its
        world states are a cell and the agents' configuration); None elsewhere."""
        if AGENTS_KEY not in self.meta.extra:
            return None
        # Read once per tables (a weak cache: nothing is added to the tables themselves).
        cached = _AGENT_LAYOUTS.get(self)
        if cached is None:
            cached = AgentLayout.from_meta(self.meta.extra.get(AGENTS_KEY), self.meta.shape)
            if cached is not None:
                _AGENT_LAYOUTS[self] = cached
        return cached

    @property
    def world_shape(self) -> tuple[int, int] | None:
        """(rows, cols) when the world's own states are the cells of a grid: `shape` for tables
        over the world, the world's shape for tables over a product (whose states are not cells)."""
        if self.product is None:
            return self.shape
        shape = self.meta.shape
        if shape is not None and shape[0] * shape[1] == self.product.n_world_states:
            return shape
        return None

    def world_state(self, state: int) -> int:
        """The world state of table state `state`: itself, or its product state's world state."""
        if self.product is None:
            return int(state)
        return int(self.product.world_state[int(state)])

    @property
    def action_names(self) -> tuple[str, ...]:
        names = self.meta.actions
        if names:
            return names
        return tuple(str(a) for a in range(self.n_actions))


#: `CompiledTables.agents`, read from the meta once per tables.
_AGENT_LAYOUTS: weakref.WeakKeyDictionary[CompiledTables, AgentLayout] = weakref.WeakKeyDictionary()


# ---------------------------------------------------------------- checking JSON

_RECOMPILE = "compile the spec again: shieldlang compile SPEC -o ARTIFACT"


def _formats() -> str:
    return " and ".join(f"`{f}`" for f in READ_FORMATS)


def _type(value: Any) -> str:
    if value is None:
        return "null"
    return {bool: "true/false", int: "a number", float: "a number", str: "a string", list: "a list", dict: "an object"}.get(
        type(value), type(value).__name__
    )


def _check_states(name: str, states: tuple[int, ...], n_states: int, where: str | None) -> None:
    bad = [s for s in states if not 0 <= s < n_states]
    if bad:
        raise DataError(f"meta `{name}` holds state {bad[0]}, outside 0..{n_states - 1}", _RECOMPILE, where)


def _copy_json(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _copy_json(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_copy_json(v) for v in value]
    return value


def check_plain_json(value: Any, depth: int = 0) -> str | None:
    """Why `value` is not plain JSON of bounded depth (None when it is)."""
    if depth > MAX_JSON_DEPTH:
        return f"nests deeper than {MAX_JSON_DEPTH} levels"
    if value is None or isinstance(value, (bool, int, str)):
        return None
    if isinstance(value, float):
        return None if math.isfinite(value) else "holds a number that is not finite"
    if isinstance(value, list):
        for item in value:
            if (why := check_plain_json(item, depth + 1)) is not None:
                return why
        return None
    if isinstance(value, dict):
        for key, item in value.items():
            if not isinstance(key, str):
                return "has a key that is not a string"
            if (why := check_plain_json(item, depth + 1)) is not None:
                return why
        return None
    return f"holds {type(value).__name__}, which JSON cannot store"


class _Reader:
    """Reads the fields of one JSON object, each checked, with errors naming the field."""

    def __init__(self, value: Any, prefix: str | None, where: str | None) -> None:
        label = f"meta `{prefix}`" if prefix else "the artifact's `meta`"
        if not isinstance(value, dict):
            raise DataError(f"{label} must be a JSON object, not {_type(value)}", _RECOMPILE, where)
        self.value: dict[str, Any] = value
        self.prefix = f"{prefix}." if prefix else ""
        self.where = where
        self.seen: set[str] = set()

    def error(self, key: str, what: str) -> DataError:
        return DataError(f"meta `{self.prefix}{key}` {what}", _RECOMPILE, self.where)

    def raw(self, key: str) -> Any:
        self.seen.add(key)
        return self.value.get(key)

    def string(self, key: str) -> str | None:
        value = self.raw(key)
        if value is not None and not isinstance(value, str):
            raise self.error(key, f"must be a string, not {_type(value)}")
        return value

    def count(self, key: str) -> int | None:
        value = self.raw(key)
        if value is not None and (type(value) is not int or value < 0):
            raise self.error(
                key, f"must be a whole number >= 0, not {value!r}" if type(value) is int else f"must be a whole number, not {_type(value)}"
            )
        return value

    def strings(self, key: str) -> tuple[str, ...] | None:
        value = self.raw(key)
        if value is None:
            return None
        if not isinstance(value, list) or not all(isinstance(item, str) for item in value):
            inner = next((item for item in value if not isinstance(item, str)), None) if isinstance(value, list) else value
            what = f"a list holding {_type(inner)}" if isinstance(value, list) else _type(value)
            raise self.error(key, f"must be a list of strings, not {what}")
        return tuple(value)

    def counts(self, key: str) -> tuple[int, ...] | None:
        value = self.raw(key)
        if value is None:
            return None
        if not isinstance(value, list) or not all(type(item) is int for item in value):
            raise self.error(key, f"must be a list of state numbers, not {_type(value)}")
        return tuple(value)

    def mapping(self, key: str, kind: str) -> dict[str, Any]:
        value = self.raw(key)
        if value is None:
            return {}
        if not isinstance(value, dict):
            raise self.error(key, f"must be an object, not {_type(value)}")
        out: dict[str, Any] = {}
        for name, item in value.items():
            if kind == "states":
                if not isinstance(item, list) or not all(type(s) is int for s in item):
                    raise self.error(f"{key}.{name}", f"must be a list of state numbers, not {_type(item)}")
                out[name] = tuple(item)
            else:
                if not isinstance(item, str):
                    raise self.error(f"{key}.{name}", f"must be a string, not {_type(item)}")
                out[name] = item
        return out

    def plain(self, key: str) -> Any:
        value = self.raw(key)
        why = check_plain_json(value)
        if why is not None:
            raise self.error(key, why)
        return value

    def rest(self) -> dict[str, Any]:
        out = {}
        for key, value in self.value.items():
            if key in self.seen:
                continue
            why = check_plain_json(value)
            if why is not None:
                raise self.error(key, why)
            out[key] = _copy_json(value)
        return out

    def done(self, known: tuple[str, ...]) -> None:
        unknown = sorted(set(self.value) - set(known))
        if unknown:
            raise self.error(unknown[0], "is not a field this version knows")
