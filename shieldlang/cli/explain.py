"""`shieldlang explain FILE --at CELL`: why (or why not) each move of one state."""

from __future__ import annotations

import argparse
import json
import re
import sys
from typing import Any

from shieldlang.cli import arguments

DESCRIPTION = """\
Ask the shield why, or why not, a move is allowed in one state, whether or not an agent ever
proposes it. Each answer has a verdict (unsafe, blocked, preferred, safe), the rule behind it,
one sentence, and for an unsafe move a witness: the shortest run the world can force into a
violation of that rule (docs/explanations.md). With --q, a safe move the preference did not
take says how the Q-values compare. FILE is a spec (.shield) or a compiled artifact (.npz).
"""

EPILOG = """\
examples:
  shieldlang explain specs/paper_clockwise.shield --at "(3, 1)"
  shieldlang explain specs/paper_clockwise.shield --at "(3, 1)" --action up
  shieldlang explain specs/paper_clockwise.shield --at "(3, 1)" --action left --q 0.1,0.2,0.3,0.9
  shieldlang explain specs/paper_clockwise.shield --at "(3, 1)" --json
  shieldlang explain specs/paper_clockwise.shield --at "(3, 1)" --png why.png   draw the witnesses
  shieldlang explain specs/taxi.shield --at 314                             a world without a map
  shieldlang explain specs/household_over_time.shield --at "(2, 3)" --monitor 4   in monitor state 4 (show lists them)

exit codes: 0 answered, 1 an error in the spec or artifact (reported), 2 a usage error (a cell
outside the world, an unknown action, Q-values of the wrong length).
"""

_CELL = re.compile(r"^\s*\(?\s*(-?\d+)\s*[, ]\s*(-?\d+)\s*\)?\s*$")
_STATE = re.compile(r"^\s*(?:state\s+)?(-?\d+)\s*$")


def cell(text: str) -> tuple[int, int] | int:
    """`(r, c)`, `r,c` or `r c` for a grid cell; `N` or `state N` for a state number."""
    found = _CELL.match(text)
    if found:
        return int(found.group(1)), int(found.group(2))
    found = _STATE.match(text)
    if found:
        return int(found.group(1))
    raise argparse.ArgumentTypeError(f'{text!r} is neither a cell "(row, col)" nor a state number')


def q_list(text: str) -> list[float]:
    """Comma-separated finite numbers, one per action."""
    parts = [p for p in re.split(r"[,\s]+", text.strip()) if p]
    if not parts:
        raise argparse.ArgumentTypeError("give one number per action, e.g. 0.1,0.2,0.3,0.4")
    return [arguments.finite_number(p) for p in parts]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", metavar="FILE", help="the spec (.shield) or artifact (.npz)")
    parser.add_argument("--at", type=cell, required=True, metavar="CELL", help='the state: "(row, col)" in a grid, N elsewhere')
    parser.add_argument("--action", metavar="A", help="the move to explain, by name or number (default: every move)")
    parser.add_argument("--q", type=q_list, metavar="Q,Q,...", help="the agent's Q-values of the state, one per action")
    parser.add_argument("--json", action="store_true", help="print the answers as JSON, for programs")
    parser.add_argument("--png", metavar="PATH", help="draw the grid with the witness paths (worlds with a map)")
    parser.add_argument(
        "--monitor",
        type=int,
        metavar="N",
        help="a shield with rules over time: ask in monitor state N at CELL (default: a run's first position there)",
    )
    arguments.add_allow_import(parser)
    arguments.add_max_states(parser)


def _usage(message: str) -> int:
    print(f"shieldlang explain: error: {message}", file=sys.stderr)
    return 2


def run(args: argparse.Namespace) -> int:
    from shieldlang.cli.show import load_any, png_path
    from shieldlang.runtime.shield import Shield

    png = png_path(args.png) if args.png else None
    tables = load_any(args.file, allow_import=args.allow_import, max_states=args.max_states)
    shield = Shield(tables)
    shape = tables.world_shape  # a shield with history: a cell means its run's first position there
    agents = tables.agents  # a grid with moving agents: a cell means the robot there, the agents at their start
    if agents is not None:
        shape = agents.shape
    if isinstance(args.at, tuple):
        if shape is None:
            return _usage(f"this world has no rows and columns: give a state number 0..{shield.n_states - 1}, not a cell")
        row, col = args.at
        if not (0 <= row < shape[0] and 0 <= col < shape[1]):
            return _usage(f"cell ({row}, {col}) is outside the {shape[0]} x {shape[1]} grid")
        world_state = row * shape[1] + col
        if agents is not None:
            first = int(tables.meta.start[0]) if tables.meta.start else 0
            first = tables.world_state(first) if tables.product is not None and first < tables.n_states else first
            world_state = int(agents.states_of(agents.config(first))[world_state])
        state = shield.start(world_state).state
        monitor = getattr(args, "monitor", None)
        if monitor is not None:
            product = tables.product
            if product is None:
                return _usage("--monitor applies to a shield with rules over time; this one has none")
            if not 0 <= monitor < product.n_monitor_states:
                return _usage(f"--monitor {monitor} is out of range (0..{product.n_monitor_states - 1})")
            state = int(product.index[world_state, monitor])
            if state < 0:
                return _usage(f"no run is at ({row}, {col}) in monitor state {monitor}; `shieldlang show FILE` shows where each can be")
    else:
        state = args.at
        if not 0 <= state < shield.n_states:
            return _usage(f"state {state} is out of range: this world has {shield.n_states} states (0..{shield.n_states - 1})")
    names = shield.action_names
    if args.action is None:
        actions = list(range(shield.n_actions))
    else:
        action = _action(args.action, names)
        if action is None:
            from shieldlang.errors import did_you_mean

            hint = did_you_mean(args.action, names)
            return _usage(f"no action {args.action!r} ({hint + ' ' if hint else ''}the actions are {', '.join(names)})")
        actions = [action]
    if args.q is not None and len(args.q) != shield.n_actions:
        return _usage(f"--q gives {len(args.q)} numbers, this world has {shield.n_actions} actions ({', '.join(names)})")
    answers = [shield.why(state, a, args.q) for a in actions]
    if png is not None:
        from shieldlang.tables.render import render_png

        paths = [w.path for w in answers if len(w.path) > 1]
        render_png(tables, png, title=f"{tables.meta.name or 'shield'}: why at {shield.explainer.state_name(state)}", paths=paths)
        print(f"wrote {png}")
    if args.json:
        print(json.dumps([_record(w, shield) for w in answers], indent=2))
    elif png is None or args.action is not None:
        print("\n".join(_lines(w, shield) for w in answers))
    return 0


def _action(text: str, names: tuple[str, ...]) -> int | None:
    if text in names:
        return names.index(text)
    lowered = [n.lower() for n in names]
    if text.lower() in lowered:
        return lowered.index(text.lower())
    if text.isdigit() and int(text) < len(names):
        return int(text)
    return None


def _record(why: Any, shield: Any) -> dict[str, Any]:
    record: dict[str, Any] = why.to_dict(shield.action_names)
    record["cells"] = [shield.explainer.state_name(s) for s in why.path]
    return record


def _lines(why: Any, shield: Any) -> str:
    name = shield.explainer.state_name
    head = f"{shield.action_names[why.action]} at {name(why.state)}: {why.verdict}"
    if why.rule_text:
        head += f" (`{why.rule_text}`)"
    lines = [head, f"  {why.text}"]
    if len(why.actions) > 1 or why.verdict in ("unsafe", "blocked"):
        run = name(why.path[0])
        for action, state in zip(why.actions, why.path[1:]):
            run += f" -{shield.action_names[action]}-> {name(state)}"
        lines.append(f"  witness: {run}")
    return "\n".join(lines)
