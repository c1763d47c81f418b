"""The results file: rows streamed as runs finish, read back to resume a sweep or to report it.

CSV is appended to and flushed after every batch, so a killed sweep loses at most the batches
in flight; the line a kill cut in half is dropped when the sweep resumes. Parquet cannot be
appended to, so a `.parquet` sweep streams into a CSV journal beside it (`OUT.journal.csv`)
and writes the Parquet file (the rows already in it and the journal's) when the sweep ends or
is interrupted; a journal left by a kill is picked up by the next run and by `report`.

Curves (`curves = true`) go to `STEM.curves.csv` beside the results, one row per episode, each
run's episodes written before its row, so a recorded row always has its curve.
"""

from __future__ import annotations

import csv
import io
import os
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from shieldlang.errors import DataError
from shieldlang.lang.printer import format_number
from shieldlang.sweep.runs import CURVE_COLUMNS, KEY_COLUMNS, MEASURE_COLUMNS, RUN_COLUMN, RunRecord

#: How each known column is read back; parameters are read as bool, int, float or text.
INTEGER_COLUMNS = frozenset({"seed", "episodes", "steps", "violations", "overrides", "final_steps", "crashes"})
FLOAT_COLUMNS = frozenset({"total_reward", "final_reward"})
BOOL_COLUMNS = frozenset({"reached_goal"})
OPTIONAL_INTEGER_COLUMNS = frozenset({"settled"})
TEXT_COLUMNS = frozenset({"spec", "condition", "agent", RUN_COLUMN})
FORMATS = (".csv", ".parquet")


def output_format(path: str | os.PathLike[str]) -> str:
    """`csv` or `parquet`, from the suffix; DataError for anything else."""
    suffix = Path(path).suffix.lower()
    if suffix not in FORMATS:
        raise DataError(
            f"unknown results format `{suffix or Path(path).name}`", hint="the results file ends in .csv or .parquet", where=str(path)
        )
    return suffix[1:]


def curves_path(path: str | os.PathLike[str]) -> Path:
    """`results.csv` -> `results.curves.csv` (also for `results.parquet`)."""
    p = Path(path)
    return p.with_name(p.stem + ".curves.csv")


def journal_path(path: str | os.PathLike[str]) -> Path:
    p = Path(path)
    return p.with_name(p.name + ".journal.csv")


def require_pyarrow(where: str) -> Any:
    try:
        import pyarrow  # noqa: F401
        import pyarrow.parquet as parquet
    except ImportError:
        raise DataError("Parquet needs pyarrow", hint="pip install 'shieldlang[parquet]', or write .csv", where=where) from None
    return parquet


# ---------------------------------------------------------------------- values as text


def format_value(value: Any) -> str:
    """A cell: `True`/`False`, empty for none, whole numbers without `.0`, other floats exact."""
    if value is None:
        return ""
    if isinstance(value, (bool, np.bool_)):
        return "True" if value else "False"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        return format_number(float(value))
    return str(value)


def parse_value(column: str, text: str, where: str) -> Any:
    """A cell read back by its column's kind; DataError naming the file, line and column."""
    try:
        if column in TEXT_COLUMNS:
            return text
        if column in INTEGER_COLUMNS:
            return int(text)
        if column in FLOAT_COLUMNS:
            return float(text)
        if column in OPTIONAL_INTEGER_COLUMNS:
            return None if text == "" else int(text)
        if column in BOOL_COLUMNS:
            if text in ("True", "False"):
                return text == "True"
            raise ValueError(text)
    except ValueError:
        raise DataError(
            f"column `{column}`: {text!r} is not what the column holds", hint="was this file written by `shieldlang sweep`?", where=where
        ) from None
    return parse_param(text)


def parse_param(text: str) -> Any:
    """A parameter's cell: bool, int, float or text, as the sweep file had it."""
    if text in ("True", "False"):
        return text == "True"
    for convert in (int, float):
        try:
            return convert(text)
        except ValueError:
            continue
    return text


# ---------------------------------------------------------------------- reading


@dataclass
class Results:
    """A results file read back: columns in order, one list per column."""

    path: str
    columns: tuple[str, ...]
    data: dict[str, list[Any]] = field(default_factory=dict)

    @property
    def param_names(self) -> tuple[str, ...]:
        """The parameter columns: those between `seed` and `episodes`."""
        start, end = self.columns.index("seed") + 1, self.columns.index("episodes")
        return self.columns[start:end]

    def __len__(self) -> int:
        return len(self.data.get(RUN_COLUMN, []))

    def column(self, name: str) -> np.ndarray:
        return np.asarray(self.data[name])

    def rows(self) -> Iterator[dict[str, Any]]:
        for i in range(len(self)):
            yield {c: self.data[c][i] for c in self.columns}


def check_header(header: Sequence[str], where: str) -> tuple[str, ...]:
    """A results header as `sweep` writes it; DataError saying what is missing."""
    header = tuple(header)
    missing = [c for c in (*KEY_COLUMNS, *MEASURE_COLUMNS, RUN_COLUMN) if c not in header]
    if missing:
        raise DataError(
            "not a sweep results file: no column " + ", ".join(f"`{c}`" for c in missing),
            hint="`shieldlang report` reads what `shieldlang sweep` writes",
            where=where,
        )
    if header.index("seed") > header.index("episodes"):
        raise DataError("not a sweep results file: `seed` comes after `episodes`", where=where)
    return header


#: The largest results CSV read (checked before reading: a million runs are about 200 MB).
MAX_RESULTS_BYTES = 256 * 1024 * 1024


def _read_csv_rows(path: Path, into: Results | None) -> Results:
    """Rows of a results CSV (a journal too), appended to `into` when given; a last line cut
    short by a kill (no newline at its end) is skipped."""
    try:
        size = path.stat().st_size
    except FileNotFoundError:
        raise DataError("no such results file", where=str(path)) from None
    except OSError as error:
        raise DataError(f"cannot read the results: {error.strerror or error}", where=str(path)) from None
    if size > MAX_RESULTS_BYTES:
        raise DataError(
            f"the results file has {size:,} bytes, more than the {MAX_RESULTS_BYTES:,} a results file may have",
            hint="a sweep writes about 200 bytes a run; split the sweep, or write .parquet",
            where=str(path),
        )
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise DataError("no such results file", where=str(path)) from None
    except (OSError, UnicodeDecodeError) as error:
        raise DataError(f"cannot read the results: {error}", where=str(path)) from None
    if text and not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]
    reader = csv.reader(io.StringIO(text))
    header = next(reader, None)
    if header is None:
        if into is not None:
            return into
        raise DataError("the results file is empty", hint="it fills as `shieldlang sweep` runs", where=str(path))
    columns = check_header(header, str(path))
    results = into if into is not None else Results(str(path), columns, {c: [] for c in columns})
    if results.columns != columns:
        raise DataError(
            f"its columns differ from {results.path}'s", hint="a journal belongs to the results file beside it", where=str(path)
        )
    for number, cells in enumerate(reader, start=2):
        if len(cells) != len(columns):
            raise DataError(f"line {number} has {len(cells)} cells, the header {len(columns)}", where=f"{path}:{number}")
        for name, cell in zip(columns, cells):
            results.data[name].append(parse_value(name, cell, f"{path}:{number}"))
    return results


def read_results(path: str | os.PathLike[str]) -> Results:
    """A results file (.csv, or .parquet with its journal if a sweep left one)."""
    kind = output_format(path)
    p = Path(path)
    if kind == "csv":
        return _read_csv_rows(p, None)
    journal = journal_path(p)
    if not p.exists():
        if journal.exists():
            return _read_csv_rows(journal, None)
        raise DataError("no such results file", where=str(p))
    parquet = require_pyarrow(str(p))
    try:
        table = parquet.read_table(p)
    except Exception as error:  # pyarrow raises several kinds for a file that is not Parquet
        raise DataError(f"cannot read the Parquet file: {error}", where=str(p)) from None
    columns = check_header(table.column_names, str(p))
    results = Results(str(p), columns, {c: list(table.column(c).to_pylist()) for c in columns})
    if journal.exists():
        _read_csv_rows(journal, results)
    return results


def read_curves(path: str | os.PathLike[str], runs: Iterable[str]) -> dict[str, np.ndarray]:
    """Per run: the reward of each training episode (float64, in episode order), for the
    runs named; episodes missing from a run's curve make it absent."""
    wanted = set(runs)
    episodes: dict[str, dict[int, float]] = {}
    where = str(path)
    try:
        handle = open(path, newline="", encoding="utf-8")
    except OSError as error:
        raise DataError(f"cannot read the curves: {error.strerror or error}", where=where) from None
    with handle:
        reader = csv.reader(handle)
        header = next(reader, None)
        if header is None or not {"run", "episode", "reward"} <= set(header):
            raise DataError("not a curves file: it needs columns run, episode, reward", where=where)
        i_run, i_episode, i_reward = header.index("run"), header.index("episode"), header.index("reward")
        for number, cells in enumerate(reader, start=2):
            if len(cells) != len(header):
                continue  # a line a kill cut short
            if cells[i_run] not in wanted:
                continue
            try:
                episodes.setdefault(cells[i_run], {})[int(cells[i_episode])] = float(cells[i_reward])
            except ValueError:
                raise DataError(f"line {number}: episode and reward must be numbers", where=f"{where}:{number}") from None
    curves: dict[str, np.ndarray] = {}
    for run, by_episode in episodes.items():
        n = max(by_episode)
        if len(by_episode) == n and min(by_episode) == 1:
            curves[run] = np.array([by_episode[e] for e in range(1, n + 1)], dtype=np.float64)
    return curves


# ---------------------------------------------------------------------- writing


class ResultsWriter:
    """Appends finished runs to the results (and curves); `open` returns the runs already there."""

    def __init__(self, path: str | os.PathLike[str], columns: tuple[str, ...], curves: bool) -> None:
        self.path = Path(path)
        self.columns = columns
        self.curves = curves
        self.kind = output_format(path)
        self.stream_path = self.path if self.kind == "csv" else journal_path(self.path)
        self.curves_path = curves_path(self.path)
        self._stream: Any = None
        self._curve_stream: Any = None
        self._written = 0

    def open(self) -> set[str]:
        """The runs already recorded (to skip); ready to append."""
        done: set[str] = set()
        if self.kind == "parquet":
            require_pyarrow(str(self.path))
            if self.path.exists():
                done.update(self._check(read_results(self.path)))
        if self.stream_path.exists() and self.stream_path.stat().st_size > 0:
            done.update(self._check(_read_csv_rows(self.stream_path, None)))
            self._drop_cut_line(self.stream_path)
            fresh = False
        else:
            fresh = True
        try:
            self._stream = open(self.stream_path, "a", newline="", encoding="utf-8")
        except OSError as error:
            raise DataError(f"cannot write the results: {error.strerror or error}", where=str(self.stream_path)) from None
        self._lock()
        if fresh:
            self._stream.write(_line(self.columns))
            self._stream.flush()
        if self.curves:
            self._open_curves(done)
        return done

    def _lock(self) -> None:
        """One writer per results file: a second sweep on the same output would run the same
        runs again and write every row twice. The lock goes with the process, even on a kill."""
        try:
            import fcntl
        except ImportError:  # not POSIX: no lock
            return
        try:
            fcntl.flock(self._stream.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            self._stream.close()
            self._stream = None
            raise DataError(
                "another `shieldlang sweep` is writing to this file",
                hint="wait for it to finish, or stop it: running the sweep again then resumes",
                where=str(self.stream_path),
            ) from None

    def _check(self, results: Results) -> list[str]:
        if results.columns != self.columns:
            raise DataError(
                "the results file holds another sweep's columns: " + ", ".join(results.columns),
                hint="give another --out, or delete the file to start afresh",
                where=results.path,
            )
        return list(results.data[RUN_COLUMN])

    @staticmethod
    def _drop_cut_line(path: Path) -> None:
        """Cut a last line a kill left without its newline, so appending starts a fresh line."""
        with open(path, "rb+") as handle:
            handle.seek(0, os.SEEK_END)
            size = handle.tell()
            if size == 0:
                return
            handle.seek(size - 1)
            if handle.read(1) == b"\n":
                return
            handle.seek(0)
            data = handle.read()
            handle.seek(0)
            handle.truncate(data.rfind(b"\n") + 1)

    def _open_curves(self, done: set[str]) -> None:
        """Keep only the curves of recorded runs (a kill may leave one without its row)."""
        path = self.curves_path
        if path.exists() and path.stat().st_size > 0:
            with open(path, newline="", encoding="utf-8") as handle:
                lines = handle.read().splitlines(keepends=True)
            kept = [lines[0]] + [line for line in lines[1:] if line.endswith("\n") and line.split(",", 1)[0] in done]
            if len(kept) != len(lines):
                path.write_text("".join(kept), encoding="utf-8")
            self._curve_stream = open(path, "a", newline="", encoding="utf-8")
        else:
            self._curve_stream = open(path, "w", newline="", encoding="utf-8")
            self._curve_stream.write(_line(CURVE_COLUMNS))

    def write(self, records: Sequence[RunRecord]) -> None:
        """Append these runs and flush: curves first, so every recorded row has its curve."""
        if self._curve_stream is not None:
            parts = []
            for rec in records:
                if rec.curve is None:
                    continue
                run = rec.row[RUN_COLUMN]
                c = rec.curve
                for i in range(c["reward"].shape[0]):
                    parts.append(
                        f"{run},{i + 1},{format_value(c['reward'][i])},{int(c['steps'][i])},{int(c['violations'][i])},{int(c['overrides'][i])}\n"
                    )
            self._curve_stream.write("".join(parts))
            self._curve_stream.flush()
        self._stream.write("".join(_line(format_value(rec.row[c]) for c in self.columns) for rec in records))
        self._stream.flush()
        self._written += len(records)

    def close(self) -> None:
        """Close the streams; for Parquet, fold the journal into the Parquet file."""
        for stream in (self._stream, self._curve_stream):
            if stream is not None:
                stream.close()
        self._stream = self._curve_stream = None
        if self.kind == "parquet" and self.stream_path.exists():
            self._write_parquet()

    def _write_parquet(self) -> None:
        import pyarrow as pa

        parquet = require_pyarrow(str(self.path))
        results = read_results(self.path)  # the Parquet rows and the journal's
        arrays = {}
        for name in self.columns:
            values = results.data[name]
            kind = _arrow_type(name, values, pa)
            if kind == pa.string() and name not in TEXT_COLUMNS:
                values = [format_value(v) for v in values]  # a parameter of mixed kinds
            arrays[name] = pa.array(values, type=kind)
        partial = self.path.with_name(self.path.name + ".partial")
        parquet.write_table(pa.table(arrays), partial)
        os.replace(partial, self.path)
        self.stream_path.unlink()


def _arrow_type(name: str, values: list[Any], pa: Any) -> Any:
    if name in TEXT_COLUMNS:
        return pa.string()
    if name in INTEGER_COLUMNS or name in OPTIONAL_INTEGER_COLUMNS:
        return pa.int64()
    if name in FLOAT_COLUMNS:
        return pa.float64()
    if name in BOOL_COLUMNS:
        return pa.bool_()
    kinds = {type(v) for v in values}
    if kinds <= {bool}:
        return pa.bool_()
    if kinds <= {int}:
        return pa.int64()
    if kinds <= {int, float}:
        return pa.float64()
    return pa.string()


def _line(cells: Iterable[str]) -> str:
    buffer = io.StringIO()
    csv.writer(buffer, lineterminator="\n").writerow(list(cells))
    return buffer.getvalue()
