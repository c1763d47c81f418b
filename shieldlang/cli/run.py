"""`shieldlang run [FILE]`: train a (shielded) tabular agent and watch it explain itself."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from shieldlang.cli import arguments

CONDITION_NAMES: tuple[str, ...] = ("L1", "L2", "L3", "L4", "none")
DEFAULT_EPISODES = 200

#: Distinct explanations printed by default (training, and again the final episode) before "... and N more".
EXPLANATION_CAP = 20

DESCRIPTION = """\
Train a tabular agent on a spec's world under one of the paper's conditions, with a progress
bar, the shield's explanations as they happen, and a summary at the end. Without FILE, the
built-in scenario of the paper (a 5 by 6 gridworld, preference: around obstacles clockwise).

conditions (the safety shield is on in L1..L4):
  L1    preferences on,  explanations off
  L2    preferences off, explanations off
  L3    preferences on,  explanations on   (default)
  L4    preferences off, explanations on
  none  no shield: plain reinforcement learning, the paper's baseline

Explanations are throttled so a person can read them: by default each distinct explanation
is printed once, the first time it is given, up to 20 of them, then "... and N more"
(--explain episode: each distinct one once per episode, without a cap; every: all of them;
surprise: only where the executed action is not what the preference alone predicts; off: none);
the final greedy episode (no exploration, no learning) prints each distinct one once too.

--learning safe (the default) lets the agent's greedy choice and its learning targets range
over the safe actions the shield allows; --learning paper keeps the paper's mechanism (over
every action: an unsafe action's value is never learned and can stay greedy). The shield's
decisions are the same either way.
"""

EPILOG = """\
examples:
  shieldlang run                                  the paper's scenario, condition L3
  shieldlang run --condition none --episodes 300  unshielded baseline
  shieldlang run specs/paper_north.shield --condition L1 --agent sarsa --seed 3
  shieldlang run --quiet --summary-json out.json  only the summary; JSON for scripts
  shieldlang run --param learning_rate=0.5 --param gamma=0.9

--summary-json writes {"episodes", "steps", "total_reward", "violations", "overrides",
"explanations", ...}: violations counts moves that crashed or broke a safety rule, overrides is
{"total", "by_kind", "by_rule"}, explanations the number of explanations given (training
episodes only; the final greedy episode is reported under "final").

exit codes: 0 success, 1 an error in the spec or a data file (reported), 2 usage.
"""


def _condition(text: str) -> str:
    from shieldlang.errors import DataError
    from shieldlang.runtime.conditions import parse_condition

    try:
        return parse_condition(text).name
    except DataError as error:
        raise argparse.ArgumentTypeError(f"{error.message} ({error.hint})") from None


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", nargs="?", metavar="FILE", help="spec file (default: the built-in paper scenario)")
    parser.add_argument(
        "--condition",
        type=_condition,
        default="L3",
        metavar="{L1,L2,L3,L4,none}",
        help="which of the paper's conditions (default: L3)",
    )
    arguments.add_learning_options(parser)
    parser.add_argument(
        "--episodes",
        type=arguments.positive,
        default=DEFAULT_EPISODES,
        metavar="N",
        help=f"training episodes (default: {DEFAULT_EPISODES})",
    )
    parser.add_argument("--seed", type=arguments.seed, default=0, metavar="N", help="seed of agent, shield and world (default: 0)")
    parser.add_argument(
        "--explain",
        choices=("first", "episode", "every", "surprise", "off"),  # runtime.policy.POLICIES
        default="first",
        help="which explanations to print during training: each distinct one the first time in the run, "
        f"at most {EXPLANATION_CAP} (default), each distinct one once per episode, every one, only surprising ones "
        "(the executed action is not what the preference alone predicts), or none",
    )
    parser.add_argument("--summary-json", metavar="PATH", help="also write the summary as JSON to PATH")
    parser.add_argument("--no-final", action="store_true", help="skip the final greedy episode")
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress bar and no explanations, only the summary")
    arguments.add_allow_import(parser)
    arguments.add_max_states(parser)


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    import agents
    from shieldlang.envs.grid_env import episode_step_limit, make_env
    from shieldlang.errors import DataError
    from shieldlang.runtime.build import compile as compile_spec
    from shieldlang.runtime.conditions import parse_condition

    if args.summary_json:
        arguments.check_output(args.summary_json, "summary")
    spec = arguments.load_spec(args.file, args.allow_import, args.max_states)
    condition = parse_condition(args.condition)
    shield = None
    if condition.shielded:
        shield = compile_spec(spec, preferences=condition.preferences, explanations=condition.explanations, seed=args.seed)
    env = make_env(spec, max_steps=args.max_steps, allow_import=args.allow_import)
    n_states, n_actions = int(env.observation_space.n), int(env.action_space.n)  # type: ignore[attr-defined]
    # A step limit for every episode: --max-steps, or the env's own, or (for a world registered
    # without one, like CliffWalking) 4 steps per state, so a greedy policy cannot circle for ever.
    max_steps = episode_step_limit(env, args.max_steps)
    params: dict[str, Any] = {"epsilon_decay_episodes": max(1, (2 * args.episodes) // 3)}
    params.update(dict(args.param))
    if args.learning is not None:
        params["learning"] = args.learning
    agent = agents.make_agent(args.agent, n_states, n_actions, seed=args.seed, **params)

    talk = not args.quiet and condition.explanations
    talk_training = talk and args.explain != "off"
    bar = tqdm(
        total=args.episodes,
        desc=f"{condition.name} {args.agent}",
        unit="ep",
        file=sys.stderr,
        disable=True if args.quiet else None,  # None: no bar when stderr is not a terminal
        dynamic_ncols=True,
        leave=False,
    )
    from shieldlang.runtime.policy import ExplanationPolicy

    policy = ExplanationPolicy(args.explain, cap=EXPLANATION_CAP if args.explain == "first" else None)

    def say(line: str) -> None:
        bar.write(line, file=sys.stdout)

    def on_training_explanation(decision: Any, episode: int, step: int) -> None:
        if policy.admit(decision, episode):
            say(f"episode {episode + 1:>4}, step {step + 1:>3}: {decision.explanation}")

    def on_episode(stats: Any) -> None:
        bar.update(1)
        bar.set_postfix(reward=f"{stats.reward:.0f}", violations=stats.violations, refresh=False)

    try:
        result = agents.train(
            env,
            agent,
            shield,
            args.episodes,
            seed=args.seed,
            on_episode=on_episode,
            on_explanation=on_training_explanation if talk_training else None,
            max_steps=max_steps,
            unsafe_penalty=args.unsafe_penalty,
        )
    finally:
        bar.close()
    if policy.held_back:
        say(f"... and {policy.held_back} more distinct explanation{'s' * (policy.held_back != 1)} (--explain episode prints them all)")

    final = None
    if not args.no_final:
        if talk:
            say("final greedy episode (no exploration, no learning):")
        shown: set[str] = set()
        repeats = [0]
        final_back: set[str] = set()

        def on_final_explanation(decision: Any, episode: int, step: int) -> None:
            text = decision.explanation
            if text is None:
                return
            if text in shown or text in final_back:
                repeats[0] += 1
                return
            if len(shown) >= EXPLANATION_CAP:
                final_back.add(text)
                return
            shown.add(text)
            say(f"  step {step + 1:>3}: {text}")

        final = agents.evaluate(env, agent, shield, on_explanation=on_final_explanation if talk else None, max_steps=max_steps)
        if talk and not shown:
            say("  (no explanation due: the shield let every move through)")
        if talk and (final_back or repeats[0]):
            parts = [f"{len(final_back)} more distinct"] if final_back else []
            if repeats[0]:
                parts.append(f"{repeats[0]} repeat{'s' * (repeats[0] != 1)} of the above")
            say(f"  ... and {' and '.join(parts)}")

    summary = result.summary()
    learning = str(getattr(getattr(agent, "params", None), "learning", "safe"))
    summary.update({"condition": condition.name, "agent": args.agent, "learning": learning, "seed": args.seed, "spec": spec.name})
    if final is not None:
        summary["final"] = final.summary()
    print(format_summary(summary, condition.description, result.rewards.tolist()))
    if args.summary_json:
        try:
            with open(args.summary_json, "w", encoding="utf-8") as handle:
                json.dump(summary, handle, indent=2)
                handle.write("\n")
        except OSError as error:
            raise DataError(f"cannot write the summary: {error.strerror or error}", where=args.summary_json) from None
    return 0


def format_summary(summary: dict[str, Any], description: str, rewards: list[float]) -> str:
    """The summary table printed at the end of a run."""
    overrides = summary["overrides"]
    rows: list[tuple[str, str]] = [
        ("episodes", str(summary["episodes"])),
        ("steps", str(summary["steps"])),
        ("total reward", f"{summary['total_reward']:.1f}"),
    ]
    if rewards:
        tail = rewards[-min(20, len(rewards)) :]
        rows.append((f"mean reward, last {len(tail)} episodes", f"{sum(tail) / len(tail):.2f}"))
    rows.append(("violations", str(summary["violations"])))
    rows.append(("overrides", str(overrides["total"])))
    for kind, count in overrides["by_kind"].items():
        rows.append((f"  {kind.replace('_', ' ')}", str(count)))
    for rule, count in overrides["by_rule"].items():
        rows.append((f"  by rule: {rule}", str(count)))
    rows.append(("explanations", str(summary["explanations"])))
    for kind, count in summary.get("explanations_by_kind", {}).items():
        rows.append((f"  {kind}", str(count)))
    final = summary.get("final")
    if final is not None:
        ending = "ended in a terminal state" if final["reached_terminal"] else "hit the step limit"
        rows.append(
            (
                "final greedy episode",
                f"reward {final['reward']:.1f} in {_count(final['steps'], 'step')}, {ending}, "
                f"{_count(final['violations'], 'violation')}, {_count(final['overrides'], 'override')}",
            )
        )
    width = max(len(label) for label, _ in rows)
    learning = f" (learning {summary['learning']})" if "learning" in summary else ""
    head = f"summary: {summary['spec']}, condition {summary['condition']} ({description}), {summary['agent']}{learning}, seed {summary['seed']}"
    return "\n".join([head] + [f"  {label:<{width}}  {value}" for label, value in rows])


def _count(n: int, noun: str) -> str:
    """ "1 step", "9 steps"."""
    return f"{n} {noun}{'' if n == 1 else 's'}"
