"""The sweep file: a TOML table of what to run, read and checked before any run starts.

    specs = ["../specs/paper_*.shield"]   # paths or globs, relative to this file
    conditions = ["none", "L1", "L3"]
    agents = ["q-learning", "sarsa"]
    seeds = 3                             # or a list: [0, 1, 2]
    episodes = 100
    curves = true                         # also record every episode (for the learning curves)
    [params]                              # a grid over agent hyper-parameters
    learning_rate = [0.1, 0.2]

Every mistake is reported as `FILE:LINE:COL: error: ...` with a hint: tomllib's own syntax
errors at the position it gives, and the sweep's (an unknown key, a wrong type, a condition or
agent that does not exist) at the line of the key, found in the text, since tomllib keeps no
positions of values.
"""

from __future__ import annotations

import glob
import math
import os
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from shieldlang.errors import DataError, Diagnostic, SpecError, did_you_mean

#: The keys of the top-level table, and what each one is (the hint for a wrong type).
KEYS: dict[str, str] = {
    "specs": "a list of spec paths or globs",
    "conditions": "a list of condition names",
    "agents": "a list of agent names",
    "seeds": "a count (0..N-1) or a list of seeds",
    "episodes": "a whole number >= 1",
    "params": "a table of agent hyper-parameters, each a value or a list of values",
    "max_steps": "a whole number >= 1 (the step limit per episode)",
    "eval_every": "a whole number >= 1 (a greedy evaluation every N episodes)",
    "unsafe_penalty": "a number (the reward taught for each replaced proposal)",
    "curves": "true or false (record every episode's reward, for learning curves)",
    "out": "the results path (.csv or .parquet), relative to the sweep file",
    "allow_import": "true or false (allow gym worlds given as `module:Class`)",
}
REQUIRED: tuple[str, ...] = ("specs", "conditions")

#: Defaults, as `shieldlang experiment` has them.
DEFAULT_AGENTS: tuple[str, ...] = ("q-learning",)
DEFAULT_SEEDS = 10
DEFAULT_EPISODES = 300

ParamValue = bool | int | float | str


@dataclass(frozen=True)
class SweepFile:
    """A checked sweep file: every name resolved, every list non-empty."""

    path: str
    specs: tuple[str, ...]
    """the spec files, as paths relative to the sweep file's folder (the `spec` column)"""
    conditions: tuple[str, ...]
    """canonical condition names (`counterclockwise` becomes `anticlockwise`)"""
    agents: tuple[str, ...]
    """canonical agent names"""
    seeds: tuple[int, ...]
    episodes: int
    params: tuple[tuple[str, tuple[ParamValue, ...]], ...]
    """(name, values) in file order: the grid is their product"""
    max_steps: int | None = None
    eval_every: int = 5
    unsafe_penalty: float | None = None
    curves: bool = False
    out: str | None = None
    """the results path given in the file, resolved against its folder"""
    allow_import: bool = False

    @property
    def folder(self) -> Path:
        return Path(self.path).resolve().parent

    def spec_path(self, label: str) -> Path:
        """The file behind a `spec` column value."""
        return self.folder / label

    @property
    def param_names(self) -> tuple[str, ...]:
        return tuple(name for name, _ in self.params)

    def grid_size(self) -> int:
        return math.prod(len(values) for _, values in self.params)

    def size(self) -> int:
        """The number of runs: specs x conditions x agents x parameter grid x seeds."""
        return len(self.specs) * len(self.conditions) * len(self.agents) * self.grid_size() * len(self.seeds)


def load_sweep(path: str | os.PathLike[str]) -> SweepFile:
    """Read and check a sweep file; SpecError (FILE:LINE:COL) or DataError on any mistake."""
    name = str(path)
    try:
        raw = Path(path).read_bytes()
    except FileNotFoundError:
        raise DataError("no such sweep file", hint="the sweep file is TOML: see docs/sweeps.md", where=name) from None
    except IsADirectoryError:
        raise DataError("the sweep file is a directory", hint="give the .toml file itself", where=name) from None
    except OSError as error:
        raise DataError(f"cannot read the sweep file: {error.strerror or error}", where=name) from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise DataError("the sweep file is not UTF-8 text", hint="a sweep file is TOML: see docs/sweeps.md", where=name) from None
    return loads_sweep(text, name)


def loads_sweep(text: str, filename: str = "<sweep>") -> SweepFile:
    """Check the text of a sweep file; relative paths are read against `filename`'s folder."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise _toml_error(text, filename, error) from None
    return _Checker(text, filename).check(data)


_TOML_POSITION = re.compile(r"\s*\(at line (\d+), column (\d+)\)\s*$")


def _toml_error(text: str, filename: str, error: tomllib.TOMLDecodeError) -> SpecError:
    message = str(error)
    match = _TOML_POSITION.search(message)
    line, column = (int(match.group(1)), int(match.group(2))) if match else (1, 1)
    message = message[: match.start()] if match else message
    lines = text.splitlines()
    source = lines[line - 1] if 0 < line <= len(lines) else None
    return SpecError(
        Diagnostic(
            filename,
            line,
            column,
            f"not valid TOML: {message[:1].lower()}{message[1:]}",
            hint="a sweep file is TOML: `key = value`, lists in [ ], text in quotes (docs/sweeps.md)",
            source_line=source,
            code="sweep-syntax",
        )
    )


class _Checker:
    """Checks the parsed table key by key, pointing each error at its key's line."""

    def __init__(self, text: str, filename: str) -> None:
        self.text = text
        self.filename = filename
        self.lines = text.splitlines()
        self.folder = Path(filename).resolve().parent if not filename.startswith("<") else Path.cwd()

    # ------------------------------------------------------------------ positions

    def _line_of(self, key: str, table: str | None = None) -> tuple[int, int]:
        """The line and column where `key = ...` is written (inside `[table]` when given)."""
        pattern = re.compile(rf"^\s*(?:\"{re.escape(key)}\"|'{re.escape(key)}'|{re.escape(key)})\s*=")
        header = re.compile(r"^\s*\[\s*([^\]]+?)\s*\]")
        current: str | None = None
        for number, line in enumerate(self.lines, start=1):
            found = header.match(line)
            if found:
                current = found.group(1).strip().strip("\"'")
                if table is None and current == key:
                    return number, line.index(key) + 1 if key in line else 1
                continue
            if current == table and pattern.match(line):
                return number, len(line) - len(line.lstrip()) + 1
        return 1, 1

    def error(self, key: str, message: str, hint: str | None = None, table: str | None = None) -> SpecError:
        line, column = self._line_of(key, table)
        source = self.lines[line - 1] if 0 < line <= len(self.lines) else None
        width = len(key) if source is not None and source[column - 1 : column - 1 + len(key)] == key else 1
        return SpecError(Diagnostic(self.filename, line, column, message, hint, "error", source, width, "sweep-value"))

    # ------------------------------------------------------------------ the keys

    def check(self, data: dict[str, Any]) -> SweepFile:
        for key in data:
            if key not in KEYS:
                hint = did_you_mean(key, KEYS, known="keys") or ""
                raise self.error(key, f"unknown key `{key}` in the sweep file", hint)
        for key in REQUIRED:
            if key not in data:
                raise DataError(f"the sweep file has no `{key}`", hint=f"add `{key} = ...`: {KEYS[key]}", where=self.filename)
        specs = self._specs(data["specs"])
        conditions = self._conditions(data["conditions"])
        agent_names = self._agents(data.get("agents", list(DEFAULT_AGENTS)))
        seeds = self._seeds(data.get("seeds", DEFAULT_SEEDS))
        episodes = self._positive("episodes", data.get("episodes", DEFAULT_EPISODES))
        params = self._params(data.get("params", {}))
        max_steps = None if "max_steps" not in data else self._positive("max_steps", data["max_steps"])
        eval_every = self._positive("eval_every", data.get("eval_every", 5))
        unsafe_penalty = None if "unsafe_penalty" not in data else self._number("unsafe_penalty", data["unsafe_penalty"])
        curves = self._flag("curves", data.get("curves", False))
        allow_import = self._flag("allow_import", data.get("allow_import", False))
        out = None
        if "out" in data:
            if not isinstance(data["out"], str) or not data["out"].strip():
                raise self.error("out", "`out` must be a path in quotes", KEYS["out"])
            out = str(self.folder / data["out"])
        self._check_agent_params(agent_names, params)
        return SweepFile(
            path=self.filename,
            specs=specs,
            conditions=conditions,
            agents=agent_names,
            seeds=seeds,
            episodes=episodes,
            params=params,
            max_steps=max_steps,
            eval_every=eval_every,
            unsafe_penalty=unsafe_penalty,
            curves=curves,
            out=out,
            allow_import=allow_import,
        )

    def _strings(self, key: str, value: Any) -> list[str]:
        items = [value] if isinstance(value, str) else value
        if not isinstance(items, list) or not all(isinstance(v, str) for v in items):
            raise self.error(key, f"`{key}` must be {KEYS[key]}, in quotes", f'e.g. {key} = ["{_EXAMPLES[key]}"]')
        items = [v.strip() for v in items if v.strip()]
        if not items:
            raise self.error(key, f"`{key}` is empty", f"name at least one: {KEYS[key]}")
        return items

    def _specs(self, value: Any) -> tuple[str, ...]:
        found: dict[str, None] = {}
        for pattern in self._strings("specs", value):
            full = pattern if os.path.isabs(pattern) else str(self.folder / pattern)
            matches = sorted(glob.glob(full, recursive=True)) if glob.has_magic(pattern) else ([full] if os.path.exists(full) else [])
            matches = [m for m in matches if os.path.isfile(m)]
            if not matches:
                what = "no spec file matches" if glob.has_magic(pattern) else "no such spec file:"
                raise self.error(
                    "specs", f"{what} `{pattern}`", f"paths and globs are read relative to the sweep file's folder, {self.folder}"
                )
            for match in matches:
                found[match if os.path.isabs(pattern) else _relative(match, self.folder)] = None
        return tuple(found)

    def _conditions(self, value: Any) -> tuple[str, ...]:
        from shieldlang.experiment.compare import condition

        names: dict[str, None] = {}
        for text in self._strings("conditions", value):
            try:
                names[condition(text).name] = None
            except DataError as error:
                raise self.error("conditions", error.message, error.hint) from None
        return tuple(names)

    def _agents(self, value: Any) -> tuple[str, ...]:
        import agents

        names: dict[str, None] = {}
        for text in self._strings("agents", value):
            try:
                made = agents.make_agent(text, 1, 1, seed=0)
            except DataError as error:
                raise self.error("agents", error.message, did_you_mean(text.lower(), agents.AGENTS, known="agents") or error.hint) from None
            names[next(name for name, cls in agents.AGENTS.items() if type(made) is cls)] = None
        return tuple(names)

    def _seeds(self, value: Any) -> tuple[int, ...]:
        if isinstance(value, int) and not isinstance(value, bool):
            if value < 1:
                raise self.error("seeds", f"`seeds = {value}`: a count of seeds is at least 1", "seeds = N runs seeds 0..N-1; or list them")
            return tuple(range(value))
        if isinstance(value, list) and value and all(isinstance(v, int) and not isinstance(v, bool) for v in value):
            if any(v < 0 for v in value):
                raise self.error("seeds", "a seed is a whole number from 0", "numpy's generators take no negative seeds")
            return tuple(dict.fromkeys(value))
        raise self.error("seeds", f"`seeds` must be {KEYS['seeds']}", "e.g. seeds = 20, or seeds = [0, 1, 2]")

    def _positive(self, key: str, value: Any) -> int:
        if not isinstance(value, int) or isinstance(value, bool) or value < 1:
            raise self.error(key, f"`{key}` must be {KEYS[key]}, got {_shown(value)}", f"e.g. {key} = {_EXAMPLES[key]}")
        return value

    def _number(self, key: str, value: Any) -> float:
        if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
            raise self.error(key, f"`{key}` must be {KEYS[key]}, got {_shown(value)}", f"e.g. {key} = {_EXAMPLES[key]}")
        return float(value)

    def _flag(self, key: str, value: Any) -> bool:
        if not isinstance(value, bool):
            raise self.error(key, f"`{key}` must be true or false, got {_shown(value)}", f"e.g. {key} = true")
        return value

    def _params(self, value: Any) -> tuple[tuple[str, tuple[ParamValue, ...]], ...]:
        if not isinstance(value, dict):
            raise self.error(
                "params", f"`params` must be {KEYS['params']}", "write it as a table: [params] then learning_rate = [0.1, 0.2]"
            )
        grid: list[tuple[str, tuple[ParamValue, ...]]] = []
        for name, raw in value.items():
            values = raw if isinstance(raw, list) else [raw]
            if not values or not all(isinstance(v, (bool, int, float, str)) for v in values):
                raise self.error(
                    name, f"parameter `{name}` must be a value or a list of values", f"e.g. {name} = [0.1, 0.2]", table="params"
                )
            grid.append((name, tuple(dict.fromkeys(values))))
        return tuple(grid)

    def _check_agent_params(self, agent_names: tuple[str, ...], params: tuple[tuple[str, tuple[ParamValue, ...]], ...]) -> None:
        """Every agent accepts every value of the grid (checked value by value, not the product)."""
        import agents
        from agents import TabularParams

        known = [f for f in TabularParams.__dataclass_fields__]
        for name, values in params:
            if name not in known:
                hint = did_you_mean(name, known, known="parameters")
                raise self.error(name, f"unknown agent parameter `{name}`", hint, table="params")
            for agent in agent_names:
                for v in values:
                    try:
                        agents.make_agent(agent, 1, 1, seed=0, **{name: v})
                    except (DataError, TypeError, ValueError) as error:
                        message = error.message if isinstance(error, DataError) else str(error)
                        raise self.error(name, f"`{name} = {_shown(v)}` for {agent}: {message}", table="params") from None


_EXAMPLES: dict[str, str] = {
    "specs": "../specs/*.shield",
    "conditions": "none",
    "agents": "q-learning",
    "episodes": "300",
    "max_steps": "100",
    "eval_every": "5",
    "unsafe_penalty": "-1",
}


def _shown(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    return repr(value)


def _relative(path: str, folder: Path) -> str:
    """`path` relative to `folder` in forward slashes (the `spec` column, the same on every OS)."""
    try:
        return Path(os.path.relpath(path, folder)).as_posix()
    except ValueError:  # another drive on Windows
        return Path(path).resolve().as_posix()
