"""The study file (TOML): conditions, counterbalancing, the map policy, the questionnaires.

    title = "..."
    conditions = ["L1", "L2", "L3", "L4"]
    counterbalance = "balanced-latin-square"     # or "random", "fixed"
    episodes = 100                               # per condition
    [map]
    policy = "participant"                       # or "participant-once", "fixed" (with spec = "x.shield")
    rows = 5
    cols = 6
    [[questionnaire]]
    id = "transparency"
    when = "after-each"                          # or "before", "after-all"
    items = [{ id = "legibility", factor = "Legibility", text = "..." }, ...]

Every problem is a DataError naming the file and the key (`paper.toml: questionnaire 2, item
3: unknown type "likret"`), with the choices as hint. `--study paper` names the shipped file
`shieldlang/studio/studies/paper.toml` (the paper's protocol and instruments).
"""

from __future__ import annotations

import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from shieldlang.errors import DataError, did_you_mean
from shieldlang.studio.grids import MAX_SIDE, PAPER_PREFERENCES
from shieldlang.studio.latin import METHODS, condition_order

ITEM_TYPES = ("likert", "number", "choice", "text")
WHEN = ("before", "after-each", "after-all")
MAP_POLICIES = ("participant", "participant-once", "fixed")
_ID = re.compile(r"^[a-z][a-z0-9_-]{0,39}$")
#: Participant codes: short, so they can be written on a sheet, and safe in a URL or a CSV cell.
CODE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_-]{0,31}$")
BUILTIN_DIR = Path(__file__).resolve().parent / "studies"


@dataclass(frozen=True)
class Item:
    """One question. `factor` is what the analysis averages it into (default: the item's id)."""

    id: str
    text: str
    type: str = "likert"
    factor: str | None = None
    points: int = 7
    low: str = "Not at all"
    high: str = "Totally"
    options: tuple[str, ...] = ()
    minimum: float | None = None
    maximum: float | None = None
    required: bool = True

    def check(self, value: Any) -> str:
        """The answer as stored (text), or a DataError saying what this item accepts."""
        where = f"item {self.id}"
        if self.type == "likert":
            if (
                isinstance(value, bool)
                or not isinstance(value, int | str)
                or str(value).strip() not in {str(p) for p in range(1, self.points + 1)}
            ):
                raise DataError(
                    f"an answer on the {self.points}-point scale is a whole number from 1 to {self.points}, not {value!r}", where=where
                )
            return str(int(value))
        if self.type == "number":
            try:
                number = float(value)
            except (TypeError, ValueError):
                raise DataError(f"the answer must be a number, not {value!r}", where=where) from None
            if (
                number != number
                or (self.minimum is not None and number < self.minimum)
                or (self.maximum is not None and number > self.maximum)
            ):
                raise DataError(f"the answer must be a number from {self.minimum} to {self.maximum}, not {value!r}", where=where)
            return format(number, "g")
        if self.type == "choice":
            if value not in self.options:
                raise DataError(f"the answer must be one of the options, not {value!r}", hint=", ".join(self.options), where=where)
            return str(value)
        if not isinstance(value, str) or len(value) > 2000:
            raise DataError("the answer must be text of at most 2000 characters", where=where)
        return value

    def to_json(self) -> dict[str, Any]:
        return {
            "id": self.id,
            "text": self.text,
            "type": self.type,
            "factor": self.factor,
            "points": self.points,
            "low": self.low,
            "high": self.high,
            "options": list(self.options),
            "min": self.minimum,
            "max": self.maximum,
            "required": self.required,
        }


@dataclass(frozen=True)
class Questionnaire:
    id: str
    title: str
    when: str
    items: tuple[Item, ...]
    instructions: str = ""
    drop: tuple[str, ...] = ()
    """items the analysis scores without (reported both ways), as the paper did for Disturbance"""

    def item(self, item_id: str) -> Item:
        for item in self.items:
            if item.id == item_id:
                return item
        hint = did_you_mean(item_id, [i.id for i in self.items])
        raise DataError(f"questionnaire {self.id!r} has no item {item_id!r}", hint=hint, where="answer")

    def to_json(self) -> dict[str, Any]:
        return {
            "id": self.id,
            "title": self.title,
            "when": self.when,
            "instructions": self.instructions,
            "items": [i.to_json() for i in self.items],
        }


@dataclass(frozen=True)
class MapPolicy:
    policy: str = "participant"
    rows: int = 5
    cols: int = 6
    start: tuple[int, int] = (4, 0)
    spec: Path | None = None


@dataclass(frozen=True)
class Step:
    """One screen of a session: `intro`, `questionnaire` (of a condition, or none), `task`, `done`."""

    kind: str
    questionnaire: str | None = None
    condition: str | None = None

    def to_json(self) -> dict[str, Any]:
        return {"kind": self.kind, "questionnaire": self.questionnaire, "condition": self.condition}


@dataclass(frozen=True)
class Study:
    title: str
    conditions: tuple[str, ...]
    questionnaires: tuple[Questionnaire, ...]
    counterbalance: str = "balanced-latin-square"
    episodes: int = 100
    agent: str = "q-learning"
    map: MapPolicy = field(default_factory=MapPolicy)
    preferences: tuple[str, ...] = tuple(PAPER_PREFERENCES)
    free_text: bool = False
    overlay: bool = False
    intro: str = ""
    codes: tuple[str, ...] = ()
    source: str = ""
    path: str = ""

    def questionnaire(self, questionnaire_id: str) -> Questionnaire:
        for q in self.questionnaires:
            if q.id == questionnaire_id:
                return q
        hint = did_you_mean(questionnaire_id, [q.id for q in self.questionnaires])
        raise DataError(f"the study has no questionnaire {questionnaire_id!r}", hint=hint, where="answer")

    def order(self, participant_index: int) -> list[str]:
        return condition_order(self.conditions, self.counterbalance, participant_index)

    def steps(self, order: list[str]) -> list[Step]:
        """The screens of one session, in order."""
        steps = [Step("intro")]
        steps += [Step("questionnaire", q.id) for q in self.questionnaires if q.when == "before"]
        for condition in order:
            steps.append(Step("task", None, condition))
            steps += [Step("questionnaire", q.id, condition) for q in self.questionnaires if q.when == "after-each"]
        steps += [Step("questionnaire", q.id) for q in self.questionnaires if q.when == "after-all"]
        steps.append(Step("done"))
        return steps

    def factor_items(self) -> dict[str, list[str]]:
        """factor -> its item ids (likert items only), for the analysis."""
        out: dict[str, list[str]] = {}
        for q in self.questionnaires:
            for item in q.items:
                if item.type == "likert" and q.when == "after-each":
                    out.setdefault(item.factor or item.id, []).append(item.id)
        return out

    def dropped(self) -> list[str]:
        return [item for q in self.questionnaires for item in q.drop]


def resolve_study_path(name: str) -> Path:
    """A study file path, or the name of a shipped one (`paper`)."""
    path = Path(name)
    if path.suffix != ".toml" and not path.exists():
        builtin = BUILTIN_DIR / f"{name}.toml"
        if builtin.is_file():
            return builtin
        shipped = sorted(p.stem for p in BUILTIN_DIR.glob("*.toml"))
        raise DataError(f"no study file {name!r}", hint=f"give a .toml file, or a shipped study: {', '.join(shipped)}", where=name)
    return path


def load_study(name: str) -> Study:
    path = resolve_study_path(name)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise DataError("no such file", hint="check the path; `--study paper` is the paper's study", where=str(path)) from None
    except (OSError, UnicodeDecodeError) as error:
        raise DataError(f"cannot read the study file: {error}", where=str(path)) from None
    return parse_study(text, str(path))


def parse_study(text: str, where: str = "<study>") -> Study:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise DataError(f"not a valid TOML file: {error}", hint="see docs/study.md for the study file's keys", where=where) from None
    reader = _Reader(data, where, "")
    reader.known(
        "title",
        "conditions",
        "counterbalance",
        "episodes",
        "agent",
        "map",
        "preferences",
        "free_text",
        "overlay",
        "intro",
        "codes",
        "questionnaire",
    )
    from shieldlang.runtime.conditions import parse_condition

    conditions = []
    for name in reader.strings("conditions", ["L1", "L2", "L3", "L4"]):
        try:
            conditions.append(parse_condition(name).name)
        except DataError as error:
            raise DataError(error.message, hint=error.hint, where=f"{where}: conditions") from None
    if len(set(conditions)) != len(conditions) or not conditions:
        raise DataError("`conditions` must name each condition once", where=f"{where}: conditions")
    counterbalance = reader.choice("counterbalance", METHODS, "balanced-latin-square")
    episodes = reader.integer("episodes", 100, 1, 2000)
    agent = reader.string("agent", "q-learning")
    preferences = tuple(reader.strings("preferences", list(PAPER_PREFERENCES)))
    for key in preferences:
        if key not in PAPER_PREFERENCES:
            raise DataError(
                f"unknown preference {key!r}", hint=f"the paper's four: {', '.join(PAPER_PREFERENCES)}", where=f"{where}: preferences"
            )
    map_policy = _map_policy(data.get("map", {}), where)
    raw = data.get("questionnaire", [])
    if not isinstance(raw, list) or not all(isinstance(q, dict) for q in raw):
        raise DataError("`questionnaire` must be a list of tables ([[questionnaire]])", where=where)
    questionnaires = tuple(_questionnaire(q, f"{where}: questionnaire {n}") for n, q in enumerate(raw, start=1))
    ids = [q.id for q in questionnaires]
    if len(set(ids)) != len(ids):
        raise DataError("two questionnaires have the same id", where=where)
    codes = tuple(reader.strings("codes", []))
    for code in codes:
        if not CODE.match(code):
            raise DataError(
                f"participant code {code!r} is not allowed", hint="letters, digits, - and _, at most 32", where=f"{where}: codes"
            )
    return Study(
        title=reader.string("title", "A shieldlang study"),
        conditions=tuple(conditions),
        questionnaires=questionnaires,
        counterbalance=counterbalance,
        episodes=episodes,
        agent=agent,
        map=map_policy,
        preferences=preferences,
        free_text=reader.boolean("free_text", False),
        overlay=reader.boolean("overlay", False),
        intro=reader.string("intro", ""),
        codes=codes,
        source=text,
        path=where,
    )


def _map_policy(data: Any, where: str) -> MapPolicy:
    reader = _Reader(data, where, "map")
    reader.known("policy", "rows", "cols", "start", "spec")
    policy = reader.choice("policy", MAP_POLICIES, "participant")
    rows, cols = reader.integer("rows", 5, 2, MAX_SIDE), reader.integer("cols", 6, 2, MAX_SIDE)
    start = data.get("start", [rows - 1, 0])
    if not (
        isinstance(start, list)
        and len(start) == 2
        and all(isinstance(v, int) for v in start)
        and 0 <= start[0] < rows
        and 0 <= start[1] < cols
    ):
        raise DataError(f"`map.start` must be a cell [row, col] inside the {rows} x {cols} grid", where=where)
    spec = None
    if policy == "fixed":
        name = reader.string("spec", "")
        if not name:
            raise DataError('`map.policy = "fixed"` needs `map.spec`, the spec file every participant sees', where=where)
        spec = (Path(where).parent / name) if not Path(name).is_absolute() else Path(name)
    return MapPolicy(policy, rows, cols, (start[0], start[1]), spec)


def _questionnaire(data: dict[str, Any], where: str) -> Questionnaire:
    reader = _Reader(data, where, "")
    reader.known("id", "title", "when", "items", "instructions", "drop", "points", "low", "high")
    qid = reader.identifier("id")
    where = where.rsplit(" ", 1)[0] + f" {qid!r}"
    defaults = {
        "points": reader.integer("points", 7, 2, 11),
        "low": reader.string("low", "Not at all"),
        "high": reader.string("high", "Totally"),
    }
    raw = data.get("items", [])
    if not isinstance(raw, list) or not raw or not all(isinstance(i, dict) for i in raw):
        raise DataError("`items` must be a non-empty list of tables", where=where)
    items = tuple(_item(i, f"{where}, item {n}", defaults) for n, i in enumerate(raw, start=1))
    ids = [i.id for i in items]
    if len(set(ids)) != len(ids):
        raise DataError("two items have the same id", where=where)
    drop = tuple(reader.strings("drop", []))
    for item in drop:
        if item not in ids:
            raise DataError(f"`drop` names {item!r}, which is no item here", hint=did_you_mean(item, ids), where=where)
    return Questionnaire(
        qid, reader.string("title", qid.title()), reader.choice("when", WHEN, "after-each"), items, reader.string("instructions", ""), drop
    )


def _item(data: dict[str, Any], where: str, defaults: dict[str, Any]) -> Item:
    reader = _Reader(data, where, "")
    reader.known("id", "text", "type", "factor", "points", "low", "high", "options", "min", "max", "required")
    kind = reader.choice("type", ITEM_TYPES, "likert")
    options = tuple(reader.strings("options", []))
    if kind == "choice" and not options:
        raise DataError('a `type = "choice"` item needs `options`', where=where)
    factor = data.get("factor")
    if factor is not None and not isinstance(factor, str):
        raise DataError("`factor` must be text", where=where)
    return Item(
        id=reader.identifier("id"),
        text=reader.string("text", ""),
        type=kind,
        factor=factor,
        points=reader.integer("points", defaults["points"], 2, 11),
        low=reader.string("low", defaults["low"]),
        high=reader.string("high", defaults["high"]),
        options=options,
        minimum=reader.number("min"),
        maximum=reader.number("max"),
        required=reader.boolean("required", True),
    )


class _Reader:
    """Typed reads of one TOML table, each failure a DataError naming the key."""

    def __init__(self, data: Any, where: str, prefix: str) -> None:
        if not isinstance(data, dict):
            raise DataError(f"`{prefix or 'the file'}` must be a table", where=where)
        self.data, self.where, self.prefix = data, where, prefix

    def _name(self, key: str) -> str:
        return f"{self.prefix}.{key}" if self.prefix else key

    def known(self, *keys: str) -> None:
        for key in self.data:
            if key not in keys:
                raise DataError(
                    f"unknown key `{self._name(key)}`", hint=did_you_mean(key, keys) or "keys: " + ", ".join(keys), where=self.where
                )

    def string(self, key: str, default: str) -> str:
        value = self.data.get(key, default)
        if not isinstance(value, str):
            raise DataError(f"`{self._name(key)}` must be text, not {type(value).__name__}", where=self.where)
        return value

    def identifier(self, key: str) -> str:
        value = self.string(key, "")
        if not _ID.match(value):
            raise DataError(
                f"`{self._name(key)}` {value!r} is not an id",
                hint="lower-case letters, digits, - and _, starting with a letter",
                where=self.where,
            )
        return value

    def strings(self, key: str, default: list[str]) -> list[str]:
        value = self.data.get(key, default)
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            raise DataError(f"`{self._name(key)}` must be a list of text", where=self.where)
        return value

    def integer(self, key: str, default: int, low: int, high: int) -> int:
        value = self.data.get(key, default)
        if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
            raise DataError(f"`{self._name(key)}` must be a whole number from {low} to {high}, not {value!r}", where=self.where)
        return value

    def number(self, key: str) -> float | None:
        value = self.data.get(key)
        if value is None:
            return None
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise DataError(f"`{self._name(key)}` must be a number", where=self.where)
        return float(value)

    def boolean(self, key: str, default: bool) -> bool:
        value = self.data.get(key, default)
        if not isinstance(value, bool):
            raise DataError(f"`{self._name(key)}` must be true or false", where=self.where)
        return value

    def choice(self, key: str, choices: tuple[str, ...], default: str) -> str:
        value = self.string(key, default)
        if value not in choices:
            raise DataError(
                f"`{self._name(key)}` {value!r} is not one of {', '.join(choices)}", hint=did_you_mean(value, choices), where=self.where
            )
        return value
