"""PRISM worlds: a PRISM MDP (or DTMC) read through stormpy's parser as the world model.

`world prism "model.prism" { constant N 5; label lava = "lava" }` names a PRISM file, relative
to the spec's own file. Storm parses it and builds its explicit model; this module turns that
model into the arrays of `WorldModel`. Rules this module fixes (docs/storm.md repeats them):

- **States** are the reachable states Storm builds, in Storm's order, with one exception: a
  model whose variables are exactly two integers `row` and `col` (from 0), every reachable
  state a different cell of the `rows x cols` rectangle they span and every cell reached, is a
  grid: its states are renumbered `row * cols + col` and it has a shape (so a grid exported with
  `--prism` reads back as the same grid). Any other model has no shape: preferences that need
  geometry say so, `prefer going towards LABEL` works on any model.
- **Actions** are the command labels (`[east]`) in the order the file first uses them; commands
  without a label are the action `step` (a DTMC has only that action). A state in which an
  action has no enabled command does not offer it: `available[s, a]` is False, the pair is a
  self-loop in the arrays and the safety pass never marks it safe. A state in which two enabled
  commands carry the same action label is refused (the action would not say which one runs).
- **Terminal states** are the deadlock states (no command enabled) and the states of the
  spec's `goal` label, as a grid's goals end an episode.
- **Labels** are the spec's: `label NAME = "TEXT"` is the model's own label TEXT when it has
  one, else the PRISM expression TEXT over the model's variables (Storm evaluates it in every
  state). The model's `init` states are the starts.
- **Rewards** come from the model's first reward structure (in file order), if any: action
  rewards (`[east] true : -1`) are paid on taking the action, state rewards (`x=5 : 10`) on the
  move that enters the state, as a grid pays `reward goal` (PRISM counts a state reward on
  leaving; a terminal goal would never pay it); transition rewards are refused.
- **Constants** the file leaves undefined must be bound with `constant NAME VALUE`.
- **Size.** Before Storm builds anything, the number of valuations of the variables (the
  product of their ranges) is compared with `max_states`: a typo in a constant must not take
  a shared machine's memory.

Storm's own messages (it logs parse errors to the process's stderr) are captured and turned
into `PrismWorldError`s: parse errors point at the PRISM file's own line and column.
Building is cached by the file's path, size and modification time, the constants and the labels.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import re
import tarfile
import tempfile
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from shieldlang.errors import DataError, Span, did_you_mean
from shieldlang.lang.syntax import ConstantDecl, OptionValue, PrismLabel, PrismWorld
from shieldlang.worlds.model import WorldModel

#: The action of commands without a label (`[] guard -> ...`), and of every DTMC state.
UNLABELLED_ACTION = "step"

#: The largest PRISM file read.
MAX_MODEL_BYTES = 64 * 1024 * 1024

#: What the label of a spec's goal is called (its states end an episode).
GOAL_LABEL = "goal"

_INSTALL_HINT = "install it with `pip install 'shieldlang[storm]'` (stormpy 2.0 or newer)"

#: The prefix of the labels this module appends to a model to have Storm evaluate expressions.
_LABEL_PREFIX = "__shieldlang_label_"

_PARSE_ERROR = re.compile(r"[Pp]arsing error at (\d+):(\d+):\s*(.*?)(?:, here:|$)", re.S)


class PrismWorldError(DataError):
    """A problem with a `world prism` block or its model.

    `item` says what the checker points at: `"path"` (the file name), `("constant", NAME)`,
    `("label", NAME)`; `prism_line`/`prism_column` a place in the PRISM file itself (its parse
    errors), `expression_column` a column inside a label's expression."""

    def __init__(
        self,
        message: str,
        hint: str | None = None,
        *,
        code: str = "prism-model",
        item: Any = "path",
        prism_line: int | None = None,
        prism_column: int | None = None,
        expression_column: int | None = None,
    ) -> None:
        super().__init__(message, hint, None, code)
        self.item = item
        self.prism_line = prism_line
        self.prism_column = prism_column
        self.expression_column = expression_column

    def __reduce__(self) -> tuple[Any, ...]:
        return (
            _rebuild_error,
            (self.message, self.hint, self.code, self.item, self.prism_line, self.prism_column, self.expression_column),
        )


def _rebuild_error(
    message: str, hint: str | None, code: str, item: Any, line: int | None, column: int | None, expr: int | None
) -> PrismWorldError:
    return PrismWorldError(message, hint, code=code, item=item, prism_line=line, prism_column=column, expression_column=expr)


# ---------------------------------------------------------------- the table read from Storm


@dataclass(frozen=True, eq=False)
class PrismTable:
    """The arrays of one built PRISM model, with the spec's labels applied.

    `variables` holds each variable's value per state (int64; booleans as 0/1).
    """

    path: str
    sha256: str
    model_type: str
    next_state: np.ndarray
    probability: np.ndarray
    reward: np.ndarray
    available: np.ndarray
    deadlock: np.ndarray
    start: np.ndarray
    action_names: tuple[str, ...]
    labels: Mapping[str, np.ndarray]
    model_labels: tuple[str, ...]
    variables: Mapping[str, np.ndarray]
    reward_name: str | None
    shape: tuple[int, int] | None
    text: str = field(repr=False, default="")

    @property
    def n_states(self) -> int:
        return int(self.next_state.shape[0])

    def valuation(self, state: int) -> str:
        """`x=1 & y=0`: how a person reading the PRISM file names a state."""
        return " & ".join(f"{name}={int(values[state])}" for name, values in self.variables.items())


def _import_stormpy() -> Any:
    try:
        import stormpy
    except ImportError:
        raise PrismWorldError(
            "a `world prism` needs stormpy to read the PRISM model, and it is not installed", _INSTALL_HINT, code="prism-no-stormpy"
        ) from None
    return stormpy


@contextlib.contextmanager
def _storm_quiet() -> Iterator[list[str]]:
    """Storm logs its errors from C++ straight to the process's stdout and stderr (file
    descriptors 1 and 2): capture them while stormpy runs, so a user sees shieldlang's message
    once, not Storm's log lines too."""
    import sys

    captured: list[str] = []
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError, AttributeError):
            pass
    saved: list[tuple[int, int]] = []
    with tempfile.TemporaryFile() as sink:
        for fd in (1, 2):
            try:
                saved.append((fd, os.dup(fd)))
                os.dup2(sink.fileno(), fd)
            except OSError:  # no such descriptor: nothing to hide
                continue
        try:
            yield captured
        finally:
            for fd, copy in saved:
                os.dup2(copy, fd)
                os.close(copy)
            sink.seek(0)
            captured.append(sink.read().decode("utf-8", "replace"))


def _storm_message(error: BaseException) -> str:
    """Storm's message without its exception class (`WrongFormatException: ...`)."""
    text = str(error).strip()
    text = re.sub(r"^[A-Za-z]+Exception:\s*", "", text)
    return text


def read_model_text(path: Path) -> str:
    """The PRISM file's text (regular file, size-limited, UTF-8); PrismWorldError otherwise."""
    try:
        info = path.stat()
    except FileNotFoundError:
        raise PrismWorldError(f"no PRISM model at `{path}`", _near_files(path), code="prism-no-file") from None
    except OSError as exc:
        raise PrismWorldError(f"cannot read the PRISM model `{path}`: {exc.strerror or exc}", code="prism-no-file") from None
    import stat

    if not stat.S_ISREG(info.st_mode):
        what = "a folder" if stat.S_ISDIR(info.st_mode) else "not a regular file"
        raise PrismWorldError(f"the PRISM model `{path}` is {what}", "name a .prism file", code="prism-no-file")
    if info.st_size > MAX_MODEL_BYTES:
        raise PrismWorldError(
            f"the PRISM model `{path}` has {info.st_size:,} bytes, more than the {MAX_MODEL_BYTES:,} a model may have", code="prism-no-file"
        )
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise PrismWorldError(f"cannot read the PRISM model `{path}`: {exc.strerror or exc}", code="prism-no-file") from None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise PrismWorldError(f"the PRISM model `{path}` is not UTF-8 text (byte {exc.start})", code="prism-no-file") from None


def _near_files(path: Path) -> str:
    """The hint of a missing model: a PRISM file of a similar name in that folder, if any."""
    try:
        names = sorted(p.name for p in path.parent.glob("*.prism"))[:200] if path.parent.is_dir() else []
    except OSError:
        names = []
    found = did_you_mean(path.name, names)
    where = "the path is relative to the spec file's folder"
    return f"{found} ({where})" if found else where


def _parse(stormpy: Any, text: str) -> Any:
    """Storm's `PrismProgram` of `text`; PrismWorldError with the line and column of a parse error."""
    with tempfile.TemporaryDirectory(prefix="shieldlang-prism-") as tmp:
        path = Path(tmp) / "model.prism"
        path.write_text(text, encoding="utf-8")
        with _storm_quiet():
            try:
                return stormpy.parse_prism_program(str(path), prism_compatibility=True)
            except Exception as exc:
                message = _storm_message(exc)
        found = _PARSE_ERROR.search(message)
        if found:
            line, column = int(found.group(1)), int(found.group(2))
            detail = " ".join(found.group(3).split()).rstrip(":, ")
            raise PrismWorldError(f"PRISM syntax: {detail}", code="prism-syntax", prism_line=line, prism_column=column)
        raise PrismWorldError(f"Storm cannot read the model: {' '.join(message.split())}", code="prism-syntax")


def _model_type(program: Any) -> str:
    kind = str(program.model_type).rsplit(".", 1)[-1].lower()
    if kind not in ("mdp", "dtmc"):
        raise PrismWorldError(
            f"the PRISM model is a {kind.upper()}; shieldlang imports MDPs and DTMCs",
            "a shield chooses among actions in discrete steps: write `mdp` (or `dtmc`) at the top of the model",
            code="prism-model-type",
        )
    return kind


def _constant_value(stormpy: Any, manager: Any, constant: Any, decl: ConstantDecl) -> Any:
    value = decl.value
    kind = constant.type
    if kind.is_boolean:
        if not isinstance(value, bool):
            raise PrismWorldError(
                f"`{decl.name}` is a bool constant, not {_show(value)}",
                f"`constant {decl.name} true`",
                code="prism-constant",
                item=("constant", decl.name),
            )
        return manager.boolean(value)
    if kind.is_integer:
        if isinstance(value, bool) or not isinstance(value, int):
            raise PrismWorldError(
                f"`{decl.name}` is an int constant, not {_show(value)}",
                f"`constant {decl.name} 5`",
                code="prism-constant",
                item=("constant", decl.name),
            )
        return manager.integer(int(value))
    if kind.is_rational:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(float(value)):
            raise PrismWorldError(
                f"`{decl.name}` is a double constant, not {_show(value)}",
                f"`constant {decl.name} 0.5`",
                code="prism-constant",
                item=("constant", decl.name),
            )
        return manager.rational(stormpy.Rational(repr(float(value))))
    raise PrismWorldError(
        f"`{decl.name}` is a constant of a type shieldlang cannot bind", code="prism-constant", item=("constant", decl.name)
    )


def _show(value: OptionValue) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    return repr(value)


def _bind_constants(stormpy: Any, program: Any, constants: Sequence[ConstantDecl]) -> Any:
    by_name = {c.name: c for c in program.constants}
    manager = program.expression_manager
    bindings: dict[Any, Any] = {}
    for decl in constants:
        constant = by_name.get(decl.name)
        if constant is None:
            names = sorted(by_name)
            hint = did_you_mean(decl.name, names) or (
                ("its constants are " + ", ".join(f"`{n}`" for n in names)) if names else "the model declares no constants"
            )
            raise PrismWorldError(
                f"the PRISM model has no constant `{decl.name}`", hint, code="prism-constant", item=("constant", decl.name)
            )
        if constant.defined:
            raise PrismWorldError(
                f"the PRISM model defines `{decl.name}` already",
                "remove the `constant` line, or leave the constant undefined in the model (`const int N;`)",
                code="prism-constant",
                item=("constant", decl.name),
            )
        bindings[constant.expression_variable] = _constant_value(stormpy, manager, constant, decl)
    unbound = [c.name for c in program.constants if not c.defined and c.name not in {d.name for d in constants}]
    if unbound:
        first = unbound[0]
        example = next(c for c in program.constants if c.name == first)
        value = "true" if example.type.is_boolean else ("0.5" if example.type.is_rational else "5")
        listed = ", ".join(f"`{n}`" for n in unbound)
        raise PrismWorldError(
            f"the PRISM model leaves {'the constant' if len(unbound) == 1 else 'the constants'} {listed} undefined",
            f"give {'it' if len(unbound) == 1 else 'each'} a value in the world block: `constant {first} {value}`",
            code="prism-unbound-constant",
        )
    if not bindings:
        return program
    with _storm_quiet():
        try:
            return program.define_undefined_constants(bindings)
        except Exception as exc:
            raise PrismWorldError(f"Storm cannot bind the constants: {_storm_message(exc)}", code="prism-constant") from None


def _variables(program: Any) -> list[tuple[str, Any, bool]]:
    """(name, expression variable, is boolean) of every variable, global ones first."""
    out: list[tuple[str, Any, bool]] = []
    for v in program.global_integer_variables:
        out.append((v.name, v, False))
    for v in program.global_boolean_variables:
        out.append((v.name, v, True))
    for module in program.modules:
        for v in module.integer_variables:
            out.append((v.name, v, False))
        for v in module.boolean_variables:
            out.append((v.name, v, True))
    return out


def _ranges(program: Any) -> list[tuple[str, int, int]] | None:
    """(name, lower, upper) of every variable, booleans as 0..1; None if a bound does not
    evaluate (Storm then reports it when it builds)."""
    out = []
    try:
        with _storm_quiet():
            substituted = program.substitute_constants()
    except Exception:
        return None
    for name, variable, boolean in _variables(substituted):
        if boolean:
            out.append((name, 0, 1))
            continue
        bounds = []
        for expression in (variable.lower_bound_expression, variable.upper_bound_expression):
            # Evaluating an expression that still holds a variable crashes Storm: check first.
            if expression.contains_variables():
                return None
            try:
                with _storm_quiet():
                    bounds.append(int(expression.simplify().evaluate_as_int()))
            except Exception:
                return None
        out.append((name, bounds[0], bounds[1]))
    return out


def _check_size(program: Any, max_states: int) -> None:
    ranges = _ranges(program)
    if ranges is None:
        return
    bound = 1
    for _, lower, upper in ranges:
        bound *= max(upper - lower + 1, 1)
    if bound > max_states:
        spans = " x ".join(f"{upper - lower + 1:,} ({name})" for name, lower, upper in ranges)
        raise PrismWorldError(
            f"the model's variables take {bound:,} valuations ({spans}), more than the limit of {max_states:,} states",
            f"check the constants; Storm builds only reachable states, so if you know there are fewer, raise the limit "
            f"(`--max-states {bound}` on the command line, `load(..., max_states={bound})` in Python)",
            code="prism-too-large",
        )


def _label_text(text: str, labels: Sequence[PrismLabel], model_labels: set[str]) -> tuple[str, dict[str, str], int]:
    """The model's text with one `label` appended per expression label (Storm evaluates them),
    the label each spec label reads, and the first appended line's number."""
    base = text if text.endswith("\n") else text + "\n"
    first_line = base.count("\n") + 1
    appended: list[str] = []
    reads: dict[str, str] = {}
    for item in labels:
        if item.name in reads:
            continue
        expression = item.expression.strip()
        quoted = expression[1:-1] if len(expression) >= 2 and expression[0] == expression[-1] == '"' else expression
        if quoted in model_labels:
            reads[item.name] = quoted
            continue
        name = f"{_LABEL_PREFIX}{len(appended)}"
        appended.append(f'label "{name}" = ({item.expression});')
        reads[item.name] = name
    return base + "".join(line + "\n" for line in appended), reads, first_line


def _label_error(
    error: PrismWorldError, labels: Sequence[PrismLabel], reads: Mapping[str, str], first_line: int, model_text: str
) -> PrismWorldError:
    """A parse error in an appended label line, as an error of the spec's label."""
    if error.prism_line is None or error.prism_line < first_line:
        return error
    index = error.prism_line - first_line
    appended = [item for item in labels if reads.get(item.name, "").startswith(_LABEL_PREFIX)]
    unique = list({item.name: item for item in appended}.values())
    if index >= len(unique):
        return error
    item = unique[index]
    prefix = len(f'label "{_LABEL_PREFIX}{index}" = (')
    column = None if error.prism_column is None else max(error.prism_column - prefix, 1)
    hint = _names_hint(model_text)
    return PrismWorldError(
        f"`{item.expression}` is neither a label of the model nor a PRISM expression over its variables: {error.message.removeprefix('PRISM syntax: ')}",
        hint,
        code="prism-label",
        item=("label", item.name),
        expression_column=column,
    )


def _names_hint(model_text: str) -> str | None:
    try:
        stormpy = _import_stormpy()
        program = _parse(stormpy, model_text)
    except PrismWorldError:
        return None
    variables = [name for name, _, _ in _variables(program)]
    labels = [label.name for label in program.labels]
    parts = []
    if variables:
        parts.append("its variables: " + ", ".join(variables))
    if labels:
        parts.append("its labels: " + ", ".join(f'"{n}"' for n in labels))
    return "; ".join(parts) or None


def load_prism_table(
    path: str | Path, constants: Sequence[ConstantDecl] = (), labels: Sequence[PrismLabel] = (), *, max_states: int | None = None
) -> PrismTable:
    """The built model of the PRISM file at `path` with `constants` bound and `labels` applied
    (cached while the file is unchanged). Raises PrismWorldError."""
    from shieldlang.lang.limits import DEFAULT_MAX_STATES

    path = Path(path)
    try:
        info = path.stat()
        stamp: tuple[int, int] = (info.st_size, info.st_mtime_ns)
    except OSError:
        stamp = (-1, -1)
    key_constants = tuple((c.name, type(c.value).__name__, c.value) for c in constants)
    key_labels = tuple((label.name, label.expression) for label in labels)
    limit = DEFAULT_MAX_STATES if max_states is None else int(max_states)
    key = (str(path.resolve()) if stamp[0] >= 0 else str(path), stamp, key_constants, key_labels)
    table = _CACHE.get(key)
    if table is None:
        # The limit is not part of the key: a model checked once under `--max-states` is
        # compiled from the cache without the limit being passed again.
        table = _build_table(path, list(constants), list(labels), limit)
        while len(_CACHE) >= _CACHE_SIZE:
            _CACHE.pop(next(iter(_CACHE)))
        _CACHE[key] = table
    return table


_CACHE: dict[Any, PrismTable] = {}
_CACHE_SIZE = 16


def _build_table(path: Path, constants: Sequence[ConstantDecl], labels: Sequence[PrismLabel], max_states: int) -> PrismTable:
    text = read_model_text(path)
    stormpy = _import_stormpy()
    program = _parse(stormpy, text)
    model_type = _model_type(program)
    model_labels = {label.name for label in program.labels}
    for item in labels:
        if any(mark in item.expression for mark in (";", "\n", "\r", "//")):
            # An expression is one expression: it may not close the label and add to the model.
            raise PrismWorldError(
                f"`{item.expression}` is not one PRISM expression (it holds `;`, a comment or a line break)",
                'write a label of the model ("pit") or one boolean expression over its variables ("x = 2 & y < 3")',
                code="prism-label",
                item=("label", item.name),
            )
    full_text, reads, first_line = _label_text(text, labels, model_labels)
    if full_text != (text if text.endswith("\n") else text + "\n"):
        try:
            program = _parse(stormpy, full_text)
        except PrismWorldError as error:
            raise _label_error(error, labels, reads, first_line, text) from None
    program = _bind_constants(stormpy, program, constants)
    _check_size(program, max_states)
    model = _build(stormpy, program)
    return _table_from_model(stormpy, program, model, path, text, model_type, reads)


def _build(stormpy: Any, program: Any) -> Any:
    options = stormpy.BuilderOptions(build_full=True)
    options.set_exploration_checks(True)  # an update out of its variable's range is an error
    with _storm_quiet():
        try:
            return stormpy.build_model(program, options=options)
        except Exception as exc:
            message = " ".join(_storm_message(exc).split())
    raise PrismWorldError(f"Storm cannot build the model: {message}", "fix the model so that PRISM or Storm builds it", code="prism-build")


def _table_from_model(
    stormpy: Any, program: Any, model: Any, path: Path, text: str, model_type: str, reads: Mapping[str, str]
) -> PrismTable:
    n_states = int(model.nr_states)
    group_start, choice_start, target, probability = _matrix_arrays(stormpy, model)
    n_choices = group_start[-1]
    choice_state = np.repeat(np.arange(n_states, dtype=np.int64), np.diff(group_start))
    # Each choice's action: its command label, or the unlabelled action.
    action_order = _action_order(program)
    choice_action_name = np.full(n_choices, -1, dtype=np.int64)
    names: list[str] = []
    labelled = np.zeros(n_choices, dtype=bool)
    if model_type == "mdp" and model.has_choice_labeling():
        choice_labeling = model.choice_labeling
        for name in sorted(choice_labeling.get_labels(), key=lambda n: (action_order.get(n, len(action_order)), n)):
            members = _bits(choice_labeling.get_choices(name), n_choices)
            both = members & labelled
            if both.any():
                state = int(choice_state[np.flatnonzero(both)[0]])
                raise PrismWorldError(
                    f"a choice of the model carries two action labels (in state {_valuation_of(model, program, state)})",
                    "shieldlang needs one action per choice",
                    code="prism-model",
                )
            choice_action_name[members] = len(names)
            labelled |= members
            names.append(name)
    unlabelled_name = UNLABELLED_ACTION
    while unlabelled_name in names:
        unlabelled_name += "_"
    deadlock = (
        _bits(model.labeling.get_states("deadlock"), n_states) if "deadlock" in model.labeling.get_labels() else np.zeros(n_states, bool)
    )
    # Storm gives a deadlock state an unlabelled self-loop; the state is terminal and offers nothing.
    real = ~deadlock[choice_state]
    if (~labelled & real).any():
        names.append(unlabelled_name)
    choice_action_name[~labelled] = len(names) - 1 if (~labelled & real).any() else 0
    n_actions = max(len(names), 1)
    if not names:
        names.append(unlabelled_name)
    pair = choice_state * n_actions + choice_action_name
    counts = np.bincount(pair[real], minlength=n_states * n_actions)
    if (counts > 1).any():
        where = int(np.flatnonzero(counts > 1)[0])
        state, action = divmod(where, n_actions)
        action_name = names[action]
        what = (
            "commands without an action label"
            if action_name == unlabelled_name and action_name not in action_order
            else f"commands labelled `[{action_name}]`"
        )
        raise PrismWorldError(
            f"in state {_valuation_of(model, program, state)} two {what} are enabled at once, so the action does not say which one runs",
            "give each command its own action label (`[east]`, `[west]`), or make their guards exclusive",
            code="prism-model",
        )
    branches = np.diff(choice_start)
    k_max = max(int(branches[real].max()) if real.any() else 1, 1)
    here = np.repeat(np.arange(n_states, dtype=np.int64), n_actions * k_max).reshape(n_states, n_actions, k_max)
    next_state = here.copy()
    prob = np.zeros((n_states, n_actions, k_max), dtype=np.float64)
    prob[:, :, 0] = 1.0  # unavailable pairs: a self-loop (never safe, never taken)
    available = np.zeros((n_states, n_actions), dtype=bool)
    real_choices = np.flatnonzero(real)
    cs, ca = choice_state[real_choices], choice_action_name[real_choices]
    available[cs, ca] = True
    prob[cs, ca, 0] = 0.0
    branch_choice = np.repeat(np.arange(n_choices, dtype=np.int64), branches)
    slot = np.arange(branch_choice.size) - np.repeat(choice_start[:-1], branches)
    keep = real[branch_choice]
    bs, ba = choice_state[branch_choice[keep]], choice_action_name[branch_choice[keep]]
    next_state[bs, ba, slot[keep]] = target[keep]
    prob[bs, ba, slot[keep]] = probability[keep]

    reward, reward_name = _rewards(model, program, next_state, choice_state, choice_action_name, real)
    start = np.asarray(sorted(int(s) for s in model.initial_states), dtype=np.int64)
    variables = _valuations(model, program)
    state_labels: dict[str, np.ndarray] = {}
    for spec_name, model_name in reads.items():
        state_labels[spec_name] = (
            _bits(model.labeling.get_states(model_name), n_states)
            if model_name in model.labeling.get_labels()
            else np.zeros(n_states, bool)
        )
    model_labels = tuple(label.name for label in program.labels if not label.name.startswith(_LABEL_PREFIX))
    shape, order = _grid_order(variables, n_states)
    table = PrismTable(
        path=str(path),
        sha256=hashlib.sha256(text.encode("utf-8")).hexdigest(),
        model_type=model_type,
        next_state=next_state,
        probability=prob,
        reward=reward,
        available=available,
        deadlock=deadlock,
        start=start,
        action_names=tuple(names),
        labels=state_labels,
        model_labels=model_labels,
        variables=variables,
        reward_name=reward_name,
        shape=None,
        text=text,
    )
    return table if order is None else _renumber(table, order, shape)


def _bits(bits: Any, size: int) -> np.ndarray:
    out = np.zeros(size, dtype=bool)
    found = np.fromiter(iter(bits), dtype=np.int64)
    out[found[found < size]] = True
    return out


def _action_order(program: Any) -> dict[str, int]:
    """Each command label's position of first use in the file."""
    order: dict[str, int] = {}
    for module in program.modules:
        for command in module.commands:
            name = str(command.action_name)
            if name and name not in order:
                order[name] = len(order)
    return order


def _matrix_arrays(stormpy: Any, model: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(state -> first choice [S+1], choice -> first branch [C+1], branch target, probability)
    of Storm's transition matrix, read as whole arrays from Storm's binary export (UMB); row by
    row through the Python API when that export is not available."""
    try:
        return _matrix_from_umb(stormpy, model)
    except Exception:  # an older stormpy or an unexpected archive: the slow, certain way
        return _matrix_from_rows(model)


def _matrix_from_umb(stormpy: Any, model: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    from stormpy import io

    n_states, n_choices = int(model.nr_states), int(model.nr_choices)
    with tempfile.TemporaryDirectory(prefix="shieldlang-prism-") as tmp:
        archive = Path(tmp) / "model.umb"
        from stormpy.developer import storage

        options = storage.UmbExportOptions()
        options.compression = type(options.compression).NO_COMPRESSION  # read once, at once: no gzip
        with _storm_quiet():
            io.export_to_umb(model, str(archive), options=options)
        with tarfile.open(archive) as tar:

            def array(name: str, dtype: Any) -> np.ndarray:
                member = tar.extractfile(name)
                if member is None:
                    raise KeyError(name)
                return np.frombuffer(member.read(), dtype=dtype)

            index = json.loads(tar.extractfile("index.json").read())  # type: ignore[union-attr]
            system = index["transition-system"]
            if int(system["#states"]) != n_states or int(system["#choices"]) != n_choices:
                raise ValueError("the archive does not match the model")
            if system.get("branch-probability-type", {}).get("type") != "double":
                raise ValueError("probabilities are not doubles")
            names = tar.getnames()
            if "state-to-choices.bin" in names:
                group_start = array("state-to-choices.bin", "<u8").astype(np.int64)
            else:
                group_start = np.arange(n_states + 1, dtype=np.int64)
            choice_start = array("choice-to-branches.bin", "<u8").astype(np.int64)
            target = array("branch-to-target.bin", "<u8").astype(np.int64)
            probability = array("branch-to-probability.bin", "<f8").astype(np.float64)
    if group_start.size != n_states + 1 or choice_start.size != n_choices + 1 or target.size != probability.size:
        raise ValueError("unexpected array sizes")
    return group_start, choice_start, target, probability


def _matrix_from_rows(model: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    matrix = model.transition_matrix
    n_states = int(model.nr_states)
    group_start = np.asarray([matrix.get_row_group_start(s) for s in range(n_states)] + [int(matrix.nr_rows)], dtype=np.int64)
    starts = [0]
    targets: list[int] = []
    values: list[float] = []
    for row in range(int(matrix.nr_rows)):
        for entry in matrix.get_row(row):
            targets.append(int(entry.column))
            values.append(float(entry.value))
        starts.append(len(targets))
    return group_start, np.asarray(starts, dtype=np.int64), np.asarray(targets, dtype=np.int64), np.asarray(values, dtype=np.float64)


def _rewards(
    model: Any, program: Any, next_state: np.ndarray, choice_state: np.ndarray, choice_action: np.ndarray, real: np.ndarray
) -> tuple[np.ndarray, str | None]:
    """float [S, A, K] from the first reward structure: action rewards on taking the action,
    state rewards on entering the state (the transition's successor)."""
    n_states, n_actions, k_max = next_state.shape
    reward = np.zeros((n_states, n_actions, k_max), dtype=np.float64)
    names = [r.name for r in program.reward_models]
    if not names or not model.reward_models:
        return reward, None
    name = names[0]
    structure = model.reward_models.get(name) if hasattr(model.reward_models, "get") else None
    if structure is None:
        name, structure = next(iter(model.reward_models.items()))
    if structure.has_transition_rewards:
        raise PrismWorldError(
            f'the reward structure "{name}" has transition rewards, which shieldlang cannot use',
            "use state rewards (`x=N : 10;`) or action rewards (`[east] true : -1;`)",
            code="prism-model",
        )
    per_pair = np.zeros((n_states, n_actions), dtype=np.float64)
    if structure.has_state_action_rewards:
        values = np.asarray(list(structure.state_action_rewards), dtype=np.float64)
        per_pair[choice_state[real], choice_action[real]] += values[real]
    reward[:] = per_pair[:, :, None]
    if structure.has_state_rewards:
        # Paid on the move that enters the state, as a grid pays `reward goal`.
        reward += np.asarray(list(structure.state_rewards), dtype=np.float64)[next_state]
    return reward, name or "reward"


def _valuations(model: Any, program: Any) -> dict[str, np.ndarray]:
    out: dict[str, np.ndarray] = {}
    if not model.has_state_valuations():
        return out
    valuations = model.state_valuations
    for name, variable, boolean in _variables(program):
        try:
            if boolean:
                values = np.asarray(list(valuations.get_boolean_values(variable.expression_variable)), dtype=np.int64)
            else:
                values = np.asarray(list(valuations.get_int64_values(variable.expression_variable)), dtype=np.int64)
        except Exception:
            continue
        if values.size == int(model.nr_states):
            out[name] = values
    return out


def _valuation_of(model: Any, program: Any, state: int) -> str:
    variables = _valuations(model, program)
    if not variables:
        return f"state {state}"
    return "(" + " & ".join(f"{name}={int(values[state])}" for name, values in variables.items()) + ")"


def _grid_order(variables: Mapping[str, np.ndarray], n_states: int) -> tuple[tuple[int, int] | None, np.ndarray | None]:
    """The shape and Storm state of each cell when the model is plainly a grid (module docstring)."""
    if set(variables) != {"row", "col"}:
        return None, None
    rows, cols = variables["row"], variables["col"]
    if rows.min() != 0 or cols.min() != 0:
        return None, None
    shape = (int(rows.max()) + 1, int(cols.max()) + 1)
    if shape[0] * shape[1] != n_states:
        return None, None
    cell = rows * shape[1] + cols
    if np.unique(cell).size != n_states:
        return None, None
    order = np.empty(n_states, dtype=np.int64)
    order[cell] = np.arange(n_states)
    return shape, order


def _renumber(table: PrismTable, order: np.ndarray, shape: tuple[int, int] | None) -> PrismTable:
    """`table` with state `order[i]` renamed `i` (order: new -> old)."""
    new_of_old = np.empty_like(order)
    new_of_old[order] = np.arange(order.size)
    return PrismTable(
        path=table.path,
        sha256=table.sha256,
        model_type=table.model_type,
        next_state=new_of_old[table.next_state[order]],
        probability=table.probability[order],
        reward=table.reward[order],
        available=table.available[order],
        deadlock=table.deadlock[order],
        start=np.sort(new_of_old[table.start]),
        action_names=table.action_names,
        labels={name: mask[order] for name, mask in table.labels.items()},
        model_labels=table.model_labels,
        variables={name: values[order] for name, values in table.variables.items()},
        reward_name=table.reward_name,
        shape=shape,
        text=table.text,
    )


# ---------------------------------------------------------------- the spec's world


def model_path(node: PrismWorld, filename: str) -> Path:
    """The PRISM file a `world prism` names: relative to the spec file's folder (to the
    current folder for a spec given as a string)."""
    path = Path(node.path)
    if path.is_absolute() or filename.startswith("<"):
        return path
    return Path(filename).parent / path


def prism_items(node: PrismWorld) -> tuple[list[ConstantDecl], list[PrismLabel]]:
    """The constants and labels of a block (the first of a repeated name counts)."""
    constants: dict[str, ConstantDecl] = {}
    labels: dict[str, PrismLabel] = {}
    for item in node.items:
        if isinstance(item, ConstantDecl):
            constants.setdefault(item.name, item)
        elif isinstance(item, PrismLabel):
            labels.setdefault(item.name, item)
    return list(constants.values()), list(labels.values())


def prism_table(node: PrismWorld, filename: str, *, max_states: int | None = None) -> PrismTable:
    """The built model of a `world prism` block (cached). Raises PrismWorldError."""
    constants, labels = prism_items(node)
    return load_prism_table(model_path(node, filename), constants, labels, max_states=max_states)


def region_masks(node: PrismWorld, labels: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The block's `region X = EXPR` lines evaluated over the label masks, in order."""
    from shieldlang.lang.syntax import RegionAlgebra, RegionAnd, RegionName, RegionNot, RegionOr

    known = dict(labels)
    out: dict[str, np.ndarray] = {}
    size = next(iter(labels.values())).size if labels else 0

    def value(expr: Any) -> np.ndarray:
        if isinstance(expr, RegionName):
            return np.asarray(known.get(expr.name, np.zeros(size, dtype=bool)), dtype=bool)
        if isinstance(expr, RegionNot):
            return ~value(expr.operand)
        if isinstance(expr, RegionAnd):
            return value(expr.left) & value(expr.right)
        if isinstance(expr, RegionOr):
            return value(expr.left) | value(expr.right)
        raise TypeError(f"not a region expression: {expr!r}")

    for item in node.items:
        if isinstance(item, RegionAlgebra) and item.name not in known:
            known[item.name] = out[item.name] = value(item.expr)
    return out


def prism_world_model(spec: Any, *, max_states: int | None = None) -> WorldModel:
    """The world model of a spec whose `.world` is a `PrismWorld` (module docstring)."""
    node = spec.world
    if not isinstance(node, PrismWorld):
        raise TypeError("prism_world_model needs a spec whose world is a `world prism` block")
    table = prism_table(node, spec.filename, max_states=max_states)
    state_labels = dict(table.labels)
    state_labels.update(region_masks(node, state_labels))
    terminal = table.deadlock.copy()
    if GOAL_LABEL in state_labels:
        terminal |= state_labels[GOAL_LABEL]
    n_states, n_actions = table.next_state.shape[:2]
    display: dict[str, Any] = {}
    if table.shape is None and table.variables and n_states <= 100_000:
        # Explanations name a state by its valuation ("x=1 & y=0"), in the PRISM file's words.
        display["state_phrases"] = [table.valuation(s) for s in range(n_states)]
    return WorldModel(
        next_state=table.next_state,
        probability=table.probability,
        reward=table.reward,
        terminal=terminal,
        start=table.start.copy(),
        action_names=table.action_names,
        state_labels=state_labels,
        bump=np.zeros((n_states, n_actions), dtype=bool),
        shape=table.shape,
        regions=frozenset(region_masks(node, table.labels)),
        description=description(node, table),
        display=display,
        available=None if table.available.all() else table.available.copy(),
    )


def description(node: PrismWorld, table: PrismTable) -> dict[str, Any]:
    """The `world` entry of an artifact's meta: kind `prism`, the path as written as its `id`,
    and in `options` the model file's hash, its type, the constants, its size and variables."""
    options: dict[str, Any] = {
        "model_sha256": table.sha256,
        "model_type": table.model_type,
        "constants": {c.name: c.value for c in prism_items(node)[0]},
        "states": table.n_states,
        "variables": list(table.variables),
    }
    out: dict[str, Any] = {"kind": "prism", "id": node.path, "options": options}
    if table.shape is not None:
        out["rows"], out["cols"] = table.shape
    return out


def fingerprint(spec: Any) -> str:
    """What a shield depends on in a `world prism` block, as text for the artifact's world hash:
    the model file's content (so an edited model makes an artifact stale), the constants and the
    labels as written."""
    node = spec.world
    table = prism_table(node, spec.filename)
    constants, labels = prism_items(node)
    lines = [f"prism {node.path} {table.sha256}"]
    lines += [f"constant {c.name} {_show(c.value)}" for c in constants]
    lines += [f"label {item.name} = {item.expression}" for item in labels]
    lines += [f"region {item.name}" for item in node.items if type(item).__name__ == "RegionAlgebra"]
    return "\n".join(lines) + "\n"


def check_span(node: PrismWorld, item: Any) -> Span:
    """Where a PrismWorldError's `item` stands in the spec."""
    if isinstance(item, tuple) and len(item) == 2:
        kind, name = item
        for entry in node.items:
            if kind == "constant" and isinstance(entry, ConstantDecl) and entry.name == name:
                return entry.span
            if kind == "label" and isinstance(entry, PrismLabel) and entry.name == name:
                return entry.expression_span
    return node.path_span
