"""What the paper reports, computed from a study's answers (`shieldlang analyze`).

Input: the study database, or its CSV export (one answer a row: participant, condition,
factor, item, value). Per factor, a participant's score in a condition is the mean of the
factor's items (without the dropped ones); the transparency score is
T = 0.385 L + 0.352 P + 0.299 E (the paper's weights: the factor loadings of its Bayesian SEM,
1.000, 0.913 and 0.777, divided by their sum). Then:

- per condition: n, mean, standard deviation, median;
- between every two conditions, per factor: the Wilcoxon signed-rank test, two-sided, with the
  normal approximation and its tie correction, zero differences dropped; z is reported as
  SPSS reports it (from the smaller rank sum, so never positive), as the paper's z are;
  * p < .05, ** p <= .001 as in the paper's figures; no correction for multiple comparisons
  (the paper made none);
- Cronbach's alpha per factor of two or more items and per condition, with every item and
  with the dropped ones removed, and alpha-if-item-deleted for every item, so a reader sees
  why an item was dropped (the paper's Disturbance: 0.20-0.55 with uncanny and weird, 0.74-0.78
  without).
"""

from __future__ import annotations

import csv
import itertools
import math
import sqlite3
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from shieldlang.errors import DataError

#: The transparency weights of the paper (relative importance of L, P, E).
TRANSPARENCY_WEIGHTS: dict[str, float] = {"Legibility": 0.385, "Predictability": 0.352, "Expectability": 0.299}
TRANSPARENCY = "Transparency"
REQUIRED_COLUMNS = ("participant", "condition", "factor", "item", "value")


@dataclass(frozen=True)
class Answer:
    participant: str
    condition: str
    factor: str
    item: str
    value: float


@dataclass
class Responses:
    """The numeric answers given within a condition, and what the study file says about them."""

    answers: list[Answer]
    source: str
    dropped: tuple[str, ...] = ()
    factor_order: list[str] = field(default_factory=list)
    condition_order: list[str] = field(default_factory=list)

    @property
    def participants(self) -> list[str]:
        return sorted({a.participant for a in self.answers})

    @property
    def conditions(self) -> list[str]:
        seen = {a.condition for a in self.answers}
        ordered = [c for c in self.condition_order if c in seen]
        return ordered + sorted(seen - set(ordered))

    @property
    def factors(self) -> list[str]:
        seen: dict[str, None] = {}
        for name in self.factor_order:
            seen[name] = None
        for a in self.answers:
            seen.setdefault(a.factor, None)
        present = {a.factor for a in self.answers}
        return [f for f in seen if f in present]

    def items_of(self, factor: str) -> list[str]:
        seen: dict[str, None] = {}
        for a in self.answers:
            if a.factor == factor:
                seen.setdefault(a.item, None)
        return list(seen)


def load_responses(path: str | Path) -> Responses:
    """The answers in a study database (.db) or its CSV export; DataError for anything else."""
    path = Path(path)
    if not path.exists():
        raise DataError("no such file", hint="give the study's .db file or its CSV export", where=str(path))
    if path.is_dir():
        raise DataError("this is a directory", hint="give the study's .db file or its CSV export", where=str(path))
    with path.open("rb") as handle:
        head = handle.read(16)
    if head.startswith(b"SQLite format 3"):
        return _from_database(path)
    size = path.stat().st_size
    if size > MAX_CSV_BYTES:
        raise DataError(
            f"the file has {size:,} bytes and is no study database: a study's CSV export is far smaller than {MAX_CSV_BYTES:,}",
            hint="give the study's .db file or its CSV export",
            where=str(path),
        )
    return _from_csv(path)


#: The largest CSV export read (checked before reading; a study of 1,000 people is a few MB).
MAX_CSV_BYTES = 256 * 1024 * 1024


def _from_database(path: Path) -> Responses:
    from shieldlang.studio.study import parse_study

    try:
        db = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
        try:
            rows = db.execute("SELECT code, condition, factor, item, value FROM answers ORDER BY rowid").fetchall()
            meta = dict(db.execute("SELECT key, value FROM meta").fetchall())
        finally:
            db.close()
    except sqlite3.DatabaseError as error:
        raise DataError(
            f"not a study database: {error}",
            hint="give a database written by `shieldlang studio --study`, or its CSV export",
            where=str(path),
        ) from None
    study = parse_study(meta["study"], str(path)) if "study" in meta else None
    answers = _numeric(((str(r[0]), str(r[1]), str(r[2]), str(r[3]), str(r[4])) for r in rows), str(path))
    if study is None:
        return Responses(answers, str(path))
    return Responses(answers, str(path), tuple(study.dropped()), list(study.factor_items()), list(study.conditions))


def _from_csv(path: Path) -> Responses:
    try:
        with path.open(newline="", encoding="utf-8-sig") as handle:
            reader = csv.DictReader(handle)
            columns = reader.fieldnames or []
            missing = [c for c in REQUIRED_COLUMNS if c not in columns]
            if missing:
                raise DataError(
                    f"the CSV has no column {missing[0]!r}",
                    hint="the columns of `shieldlang studio`'s export: "
                    + ", ".join(REQUIRED_COLUMNS)
                    + " (and position, questionnaire, answered)",
                    where=str(path),
                )
            rows = [(r["participant"], r["condition"], r["factor"], r["item"], r["value"]) for r in reader]
    except UnicodeDecodeError:
        raise DataError("this is not a text CSV file", hint="give the study's .db file or its CSV export", where=str(path)) from None
    except csv.Error as error:
        raise DataError(f"not a readable CSV file: {error}", where=str(path)) from None
    return Responses(_numeric(rows, str(path)), str(path))


def _numeric(rows: Iterable[tuple[str, ...]], where: str) -> list[Answer]:
    """The answers given within a condition with a numeric value (demographics have no
    condition and are left out). A duplicate answer is an error: the data would be ambiguous."""
    out: list[Answer] = []
    seen: set[tuple[str, str, str]] = set()
    for participant, condition, factor, item, value in rows:
        if not condition or value is None or value == "":
            continue
        try:
            number = float(value)
        except ValueError:
            continue
        if not math.isfinite(number):
            raise DataError(f"participant {participant}, {item} under {condition}: the value {value!r} is not a finite number", where=where)
        key = (participant, condition, item)
        if key in seen:
            raise DataError(
                f"participant {participant} answered {item} under {condition} twice",
                hint="one answer per participant, condition and item",
                where=where,
            )
        seen.add(key)
        out.append(Answer(participant, condition, factor or item, item, number))
    if not out:
        raise DataError(
            "no answers given within a condition", hint="the analysis needs the Likert answers of at least one condition", where=where
        )
    return out


# -- statistics -----------------------------------------------------------------------------------


@dataclass(frozen=True)
class Descriptive:
    n: int
    mean: float
    sd: float
    median: float

    @property
    def sem(self) -> float:
        return self.sd / math.sqrt(self.n) if self.n > 1 else float("nan")


@dataclass(frozen=True)
class Wilcoxon:
    factor: str
    first: str
    second: str
    n: int
    """pairs with a non-zero difference"""
    w_plus: float
    w_minus: float
    z: float
    p: float
    higher: str | None
    """the condition scored higher (by the larger rank sum of the differences), None if tied"""

    @property
    def stars(self) -> str:
        return stars(self.p)


def stars(p: float) -> str:
    """The paper's marks: ** for p <= .001, * for p < .05."""
    if p <= 0.001:
        return "**"
    if p < 0.05:
        return "*"
    return ""


def describe(values: Sequence[float]) -> Descriptive:
    array = np.asarray(values, dtype=np.float64)
    n = int(array.size)
    if n == 0:
        return Descriptive(0, float("nan"), float("nan"), float("nan"))
    return Descriptive(n, float(array.mean()), float(array.std(ddof=1)) if n > 1 else float("nan"), float(np.median(array)))


def wilcoxon_signed_rank(first: Sequence[float], second: Sequence[float]) -> tuple[int, float, float, float, float]:
    """(n, W+, W-, z, p) of paired samples: zero differences dropped, average ranks for ties,
    the normal approximation with tie correction and no continuity correction (SPSS's
    asymptotic test); z from the smaller rank sum, so z <= 0; p two-sided."""
    from scipy.stats import norm, rankdata

    differences = np.asarray(second, dtype=np.float64) - np.asarray(first, dtype=np.float64)
    differences = differences[differences != 0]
    n = int(differences.size)
    if n == 0:
        return 0, 0.0, 0.0, 0.0, 1.0
    ranks = rankdata(np.abs(differences))
    w_plus = float(ranks[differences > 0].sum())
    w_minus = float(ranks[differences < 0].sum())
    _, counts = np.unique(np.abs(differences), return_counts=True)
    variance = n * (n + 1) * (2 * n + 1) / 24 - float((counts**3 - counts).sum()) / 48
    if variance <= 0:
        return n, w_plus, w_minus, 0.0, 1.0
    z = (min(w_plus, w_minus) - n * (n + 1) / 4) / math.sqrt(variance)
    return n, w_plus, w_minus, float(z), float(min(1.0, 2 * norm.cdf(z)))


def cronbach_alpha(matrix: np.ndarray) -> float:
    """Cronbach's alpha of a participants x items matrix (complete rows only); nan when it is
    undefined (fewer than 2 items or 2 rows, or no variance in the total)."""
    matrix = np.asarray(matrix, dtype=np.float64)
    if matrix.ndim != 2 or matrix.shape[1] < 2 or matrix.shape[0] < 2:
        return float("nan")
    k = matrix.shape[1]
    total = matrix.sum(axis=1).var(ddof=1)
    if total == 0:
        return float("nan")
    return float(k / (k - 1) * (1 - matrix.var(axis=0, ddof=1).sum() / total))


def alpha_label(alpha: float) -> str:
    """George and Mallery's rule of thumb, the words the paper uses."""
    if math.isnan(alpha):
        return "undefined"
    for bound, word in ((0.9, "excellent"), (0.8, "good"), (0.7, "acceptable"), (0.6, "questionable"), (0.5, "poor")):
        if alpha >= bound:
            return word
    return "unacceptable"


@dataclass
class Reliability:
    factor: str
    items: list[str]
    kept: list[str]
    alpha_all: dict[str, float]
    alpha_kept: dict[str, float]
    if_deleted: dict[str, dict[str, float]]
    """condition -> item -> alpha without that item"""
    n: dict[str, int]


@dataclass
class Analysis:
    source: str
    participants: list[str]
    conditions: list[str]
    factors: list[str]
    dropped: tuple[str, ...]
    scores: dict[str, dict[str, dict[str, float]]]
    """factor -> condition -> participant -> score"""
    descriptives: dict[str, dict[str, Descriptive]]
    tests: list[Wilcoxon]
    reliability: list[Reliability]
    n_answers: int

    def test(self, factor: str, first: str, second: str) -> Wilcoxon:
        for t in self.tests:
            if t.factor == factor and {t.first, t.second} == {first, second}:
                return t
        raise KeyError((factor, first, second))

    def to_json(self) -> dict[str, Any]:
        def number(x: float) -> float | None:
            return None if math.isnan(x) else round(x, 6)

        return {
            "source": self.source,
            "participants": len(self.participants),
            "conditions": self.conditions,
            "dropped": list(self.dropped),
            "descriptives": {
                f: {c: {"n": d.n, "mean": number(d.mean), "sd": number(d.sd), "median": number(d.median)} for c, d in by.items()}
                for f, by in self.descriptives.items()
            },
            "wilcoxon": [
                {
                    "factor": t.factor,
                    "first": t.first,
                    "second": t.second,
                    "n": t.n,
                    "w_plus": t.w_plus,
                    "w_minus": t.w_minus,
                    "z": round(t.z, 6),
                    "p": round(t.p, 6),
                    "stars": t.stars,
                    "higher": t.higher,
                }
                for t in self.tests
            ],
            "cronbach_alpha": [
                {
                    "factor": r.factor,
                    "items": r.items,
                    "kept": r.kept,
                    "all_items": {c: number(a) for c, a in r.alpha_all.items()},
                    "kept_items": {c: number(a) for c, a in r.alpha_kept.items()},
                    "if_item_deleted": {c: {i: number(a) for i, a in by.items()} for c, by in r.if_deleted.items()},
                }
                for r in self.reliability
            ],
        }


def analyze(responses: Responses, drop: Sequence[str] | None = None) -> Analysis:
    """Everything `shieldlang analyze` reports. `drop`: items scored without (None: the study
    file's `drop`, when the input is its database)."""
    dropped = tuple(responses.dropped if drop is None else drop)
    known = {a.item for a in responses.answers}
    for item in dropped:
        if item not in known:
            from shieldlang.errors import did_you_mean

            raise DataError(f"--drop names {item!r}, which no answer has", hint=did_you_mean(item, known), where=responses.source)
    conditions, factors = responses.conditions, responses.factors
    values: dict[tuple[str, str, str], float] = {(a.participant, a.condition, a.item): a.value for a in responses.answers}
    participants = responses.participants

    scores: dict[str, dict[str, dict[str, float]]] = {}
    reliability: list[Reliability] = []
    for factor in factors:
        items = responses.items_of(factor)
        kept = [i for i in items if i not in dropped] or items
        scores[factor] = {}
        for condition in conditions:
            by_participant = {}
            for p in participants:
                keys = [(p, condition, i) for i in kept]
                if all(key in values for key in keys):
                    by_participant[p] = float(np.mean([values[key] for key in keys]))
            scores[factor][condition] = by_participant
        if len(items) >= 2:
            reliability.append(_reliability(factor, items, kept, conditions, participants, values))
    if all(f in scores for f in TRANSPARENCY_WEIGHTS):
        scores[TRANSPARENCY] = {
            c: {
                p: sum(w * scores[f][c][p] for f, w in TRANSPARENCY_WEIGHTS.items())
                for p in participants
                if all(p in scores[f][c] for f in TRANSPARENCY_WEIGHTS)
            }
            for c in conditions
        }
        index = factors.index("Expectability") + 1
        factors = factors[:index] + [TRANSPARENCY] + factors[index:]

    descriptives = {f: {c: describe(list(scores[f][c].values())) for c in conditions} for f in factors}
    tests = []
    for factor in factors:
        for first, second in itertools.combinations(conditions, 2):
            paired = [p for p in participants if p in scores[factor][first] and p in scores[factor][second]]
            a = [scores[factor][first][p] for p in paired]
            b = [scores[factor][second][p] for p in paired]
            n, w_plus, w_minus, z, p_value = wilcoxon_signed_rank(a, b)
            higher = second if w_plus > w_minus else first if w_minus > w_plus else None
            tests.append(Wilcoxon(factor, first, second, n, w_plus, w_minus, z, p_value, higher))
    return Analysis(
        responses.source, participants, conditions, factors, dropped, scores, descriptives, tests, reliability, len(responses.answers)
    )


def _reliability(
    factor: str,
    items: list[str],
    kept: list[str],
    conditions: list[str],
    participants: list[str],
    values: dict[tuple[str, str, str], float],
) -> Reliability:
    alpha_all, alpha_kept, if_deleted, counts = {}, {}, {}, {}
    for condition in conditions:
        rows = [[values[(p, condition, i)] for i in items] for p in participants if all((p, condition, i) in values for i in items)]
        matrix = np.array(rows, dtype=np.float64).reshape(len(rows), len(items))
        counts[condition] = len(rows)
        alpha_all[condition] = cronbach_alpha(matrix)
        alpha_kept[condition] = cronbach_alpha(matrix[:, [items.index(i) for i in kept]])
        if_deleted[condition] = (
            {item: cronbach_alpha(np.delete(matrix, j, axis=1)) for j, item in enumerate(items)} if len(items) >= 3 else {}
        )
    return Reliability(factor, items, kept, alpha_all, alpha_kept, if_deleted, counts)


# -- the report -----------------------------------------------------------------------------------


def _f(x: float, digits: int = 2) -> str:
    return "-" if math.isnan(x) else f"{x:.{digits}f}"


def _p(p: float) -> str:
    """p as the paper writes it: p=.017, p<.001."""
    if p < 0.001:
        return "p<.001"
    return "p=" + f"{p:.3f}".lstrip("0")


def format_report(result: Analysis, all_tests: bool = False) -> str:
    lines = [
        f"study: {result.source}: {len(result.participants)} participants, {len(result.conditions)} conditions "
        f"({' '.join(result.conditions)}), {result.n_answers} answers within conditions",
        "",
        "mean (sd) per condition, and the number of participants scored",
    ]
    width = max(len(f) for f in result.factors) + 2
    lines.append(" " * width + "".join(f"{c:<18}" for c in result.conditions))
    for factor in result.factors:
        cells = "".join(f"{_f(d.mean) + ' (' + _f(d.sd) + ')':<12}{'n=' + str(d.n):<6}" for d in result.descriptives[factor].values())
        lines.append(f"{factor:<{width}}{cells}")
    weights = " + ".join(f"{w} {f[0]}" for f, w in TRANSPARENCY_WEIGHTS.items())
    if TRANSPARENCY in result.factors:
        lines.append(f"({TRANSPARENCY} = {weights})")
    lines += [
        "",
        "Wilcoxon signed-rank tests between conditions (two-sided, normal approximation; * p<.05, ** p<=.001;"
        + (" every pair)" if all_tests else " significant pairs; --all-tests lists every pair)"),
    ]
    for factor in result.factors:
        shown = [t for t in result.tests if t.factor == factor and (all_tests or t.p < 0.05)]
        if not shown:
            lines.append(f"  {factor:<{width}}no significant difference")
        for index, t in enumerate(shown):
            higher = f"{t.higher} higher" if t.higher else "no direction"
            label = factor if index == 0 else ""
            lines.append(f"  {label:<{width}}{t.second} vs {t.first}: z={t.z:.3f}, {_p(t.p)} {t.stars:<2}  ({higher}, n={t.n})")
    if result.reliability:
        lines += ["", "Cronbach's alpha per factor and condition"]
        for r in result.reliability:
            cells = "  ".join(f"{c} {_f(r.alpha_all[c])}" for c in result.conditions)
            lines.append(f"  {r.factor:<{width}}{cells}   ({len(r.items)} items)")
            if r.kept != r.items:
                gone = [i for i in r.items if i not in r.kept]
                cells = "  ".join(f"{c} {_f(r.alpha_kept[c])}" for c in result.conditions)
                lines.append(f"  {'':<{width}}{cells}   without {', '.join(gone)} (scored so)")
            low = [c for c in result.conditions if not math.isnan(r.alpha_all[c]) and r.alpha_all[c] < 0.6]
            for condition in low:
                deleted = ", ".join(f"{i} {_f(a)}" for i, a in r.if_deleted[condition].items())
                if deleted:
                    lines.append(f"  {'':<{width}}{condition}: {alpha_label(r.alpha_all[condition])}; alpha if item deleted: {deleted}")
    return "\n".join(lines)


def tests_csv(result: Analysis) -> str:
    """Every test as CSV: factor, first, second, n, w_plus, w_minus, z, p, stars, higher."""
    import io

    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(["factor", "first", "second", "n", "w_plus", "w_minus", "z", "p", "stars", "higher"])
    for t in result.tests:
        writer.writerow([t.factor, t.first, t.second, t.n, t.w_plus, t.w_minus, f"{t.z:.6f}", f"{t.p:.6f}", t.stars, t.higher or ""])
    return buffer.getvalue()
