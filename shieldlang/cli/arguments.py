"""Argument types shared by the commands, so every command words a bad number the same way and
argparse reports it as a usage error (exit 2) naming the option."""

from __future__ import annotations

import argparse
from typing import Any

from shieldlang.lang.limits import DEFAULT_MAX_STATES


def whole_number(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None


def positive(text: str) -> int:
    """A whole number >= 1 (episodes, seeds, examples, steps, jobs)."""
    value = whole_number(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def seed(text: str) -> int:
    """A whole number >= 0: numpy's generators take no negative seeds."""
    value = whole_number(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"a seed is a whole number from 0, got {value}")
    return value


def number(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None


def finite_number(text: str) -> float:
    """A number that is neither infinite nor NaN (a reward, a penalty)."""
    import math

    value = number(text)
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
    return value


def parameter(text: str) -> tuple[str, Any]:
    """`NAME=VALUE` for an agent hyper-parameter; VALUE read as int, else float, else text."""
    name, sep, raw = text.partition("=")
    if not sep or not name.strip():
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE, got {text!r}")
    value: Any = raw.strip()
    for convert in (int, float):
        try:
            value = convert(raw)
            break
        except ValueError:
            continue
    key = name.strip().replace("-", "_")
    _check_parameter(key, value)
    return key, value


def _check_parameter(name: str, value: Any) -> None:
    """A known parameter's value as the agents would refuse it, as a usage error now
    (unknown names are left to `agents.make_agent`, which lists the known ones)."""
    from agents.base import TabularParams, check_parameter
    from shieldlang.errors import DataError

    if name not in TabularParams.names():
        return
    try:
        check_parameter(name, value)
    except DataError as error:
        raise argparse.ArgumentTypeError(f"{error.message} ({error.hint})" if error.hint else error.message) from None


#: The learners of `agents.make_agent` (listed here so `--help` needs no import of agents).
AGENT_NAMES: tuple[str, ...] = ("q-learning", "sarsa", "expected-sarsa", "double-q")


def add_learning_options(parser: argparse.ArgumentParser) -> None:
    """--agent, --param, --max-steps, --unsafe-penalty: how the agent learns (`run`, `experiment`)."""
    parser.add_argument("--agent", choices=AGENT_NAMES, default="q-learning", help="the learner (default: q-learning)")
    parser.add_argument(
        "--param",
        type=parameter,
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="an agent hyper-parameter (learning_rate, gamma, epsilon_start, epsilon_end, "
        "epsilon_decay_episodes (default: 2/3 of the episodes), epsilon_schedule, initial_q)",
    )
    parser.add_argument(
        "--max-steps",
        type=positive,
        default=None,
        metavar="N",
        help="step limit per episode (default: the world's own; 4 per state where it has none)",
    )
    parser.add_argument(
        "--learning",
        choices=("safe", "paper"),
        default=None,
        help="how the agent learns under a shield: safe (default: its greedy choice and targets range over "
        "the safe actions) or paper (over every action, the paper's mechanism)",
    )
    parser.add_argument(
        "--unsafe-penalty",
        type=finite_number,
        default=None,
        metavar="R",
        help="also teach the agent reward R for each proposal the shield replaced "
        "(Alshiekh et al.'s remedy; default: off, as in the paper: it learns from executed actions only)",
    )


def load_spec(path: str | None, allow_import: bool = False, max_states: int = DEFAULT_MAX_STATES) -> Any:
    """The spec at `path`, or the built-in paper scenario when no FILE was given."""
    from shieldlang.lang.loading import load, load_builtin

    return load(path, allow_import=allow_import, max_states=max_states) if path is not None else load_builtin()


def add_max_states(parser: argparse.ArgumentParser) -> None:
    """--max-states N: the one option that raises the grid size limit, for every command that loads a spec."""
    parser.add_argument(
        "--max-states",
        type=positive,
        default=DEFAULT_MAX_STATES,
        metavar="N",
        help=f"refuse a grid with more than N states (rows x cols) before allocating it (default: {DEFAULT_MAX_STATES:,})",
    )


def add_allow_import(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--allow-import",
        action="store_true",
        help="allow gym worlds given as `module:Class` (this imports and runs that module)",
    )


def check_output(path: str, what: str) -> None:
    """Refuse an output path that cannot be written, before any work starts: an experiment of
    an hour must not end in "cannot write". Checks the folder (exists, is a folder, writable),
    the name (not a folder, not too long) and an existing file (writable); nothing is created."""
    import os

    from shieldlang.errors import DataError

    absolute = os.path.abspath(path)
    folder, name = os.path.split(absolute)
    if os.path.isdir(absolute):
        raise DataError(f"the {what} path is a directory", hint=f"give a file name, e.g. {os.path.join(path, 'out.' + what)}", where=path)
    if not os.path.lexists(folder):
        raise DataError(f"cannot write the {what}: no such folder", hint=f"create {folder} first", where=path)
    if not os.path.isdir(folder):
        raise DataError(f"cannot write the {what}: {folder} is not a folder", where=path)
    try:
        longest = os.pathconf(folder, "PC_NAME_MAX")
    except (OSError, ValueError, AttributeError):
        longest = 255
    if len(os.fsencode(name)) > longest:
        raise DataError(
            f"cannot write the {what}: the file name is too long ({len(os.fsencode(name))} bytes, at most {longest})",
            where=path[:80] + "...",
        )
    if os.path.lexists(absolute):
        if not os.access(absolute, os.W_OK):
            raise DataError(f"cannot write the {what}: the file is not writable", where=path)
    elif not os.access(folder, os.W_OK | os.X_OK):
        raise DataError(f"cannot write the {what}: the folder is not writable", where=path)
