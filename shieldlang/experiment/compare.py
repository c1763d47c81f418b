"""The paper's one quantitative result: accumulated reward of preference shields against plain Q-learning.

    result = run_experiment(spec, ["none", "north", "south", "clockwise", "anticlockwise"],
                            seeds=10, episodes=300)
    result.write_csv("out.csv")                 # condition, seed, episode, reward, cumulative_reward, violations
    print(result.format_summary())

A *condition* names what stands between the agent and the world:

    none            no shield: traditional Q-learning, the baseline of the paper's figure
    north, south    the file's safety rules, with the one preference `prefer going north` (south)
    clockwise       ... `prefer avoiding obstacles clockwise`
    anticlockwise   ... `prefer avoiding obstacles anticlockwise`
    spec            the file's own safety and preference rules
    L1 .. L4        the paper's presets on the file's own rules (the safety shield on in all four)

The variant specs are built through the language: the file's syntax tree with its preferences
block replaced, printed with `shieldlang.lang.printer.format_spec` and checked again with `loads`, so a
variant is exactly the spec a user would get by editing that one line. Explanations are off for
the preference conditions: they never change an action, so they cannot change a curve (L1 and L3,
L2 and L4, give identical rows).

One *run* is one (condition, seed): a fresh agent trained for `episodes` episodes with
`agents.train`, the loop `shieldlang run` uses, so the experiment measures exactly what a user
gets. Every `eval_every` episodes, and after the last, the current greedy policy plays one
episode without learning (shielded in shielded conditions, since the shield stays on after
exploration). It succeeds when it reaches a goal in the fewest moves a path that breaks no
safety rule needs (on a grid; elsewhere, when it reaches a goal at all): a shielded random walk
finds the goal of a small grid sooner or later, so merely arriving would say little. `settled`
is the number of training episodes after which every later evaluation succeeded, None when the
last one failed.

Speed: the whole paper comparison (5 conditions x 10 seeds x 300 episodes) is 15 000 episodes
of `agents.train`; on two cores the whole command takes about 1 s (benchmarks/bench_experiment.py),
so there is no separate, leaner loop here.

Randomness: a run's seed `s` gives four independent streams (`numpy.random.SeedSequence(s)`):
the agent's exploration, the shield's random safe replacements, the world's own randomness
(slippery ice), and the greedy evaluations' tie-breaking and replacements. The evaluations therefore do not disturb training, and a run is
the same whatever process runs it and whatever else runs: rows do not depend on `jobs`.
"""

from __future__ import annotations

import collections
import dataclasses
import math
import os
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from shieldlang.errors import DataError, closest
from shieldlang.lang import syntax as ast
from shieldlang.lang.limits import DEFAULT_MAX_STATES
from shieldlang.lang.printer import format_number
from shieldlang.lang.spec import Spec
from shieldlang.runtime.conditions import CONDITIONS as PRESETS
from shieldlang.runtime.conditions import Condition
from shieldlang.worlds.model import WorldModel

#: CSV columns, in order (docs/design.md, "The command line").
CSV_COLUMNS: tuple[str, ...] = ("condition", "seed", "episode", "reward", "cumulative_reward", "violations")

#: The comparison of the paper's figure "Accumulated Rewards".
PAPER_CONDITIONS: tuple[str, ...] = ("none", "north", "south", "clockwise", "anticlockwise")

#: The single preference rule each preference condition swaps in.
PREFERENCE_RULES: Mapping[str, ast.PreferenceRule] = {
    "north": ast.PreferDirection(ast.Direction.UP),
    "south": ast.PreferDirection(ast.Direction.DOWN),
    "clockwise": ast.PreferAvoiding(ast.Rotation.CLOCKWISE),
    "anticlockwise": ast.PreferAvoiding(ast.Rotation.ANTICLOCKWISE),
}

#: Every condition name `--compare` accepts, in the order `--help` lists them.
CONDITION_NAMES: tuple[str, ...] = (*PAPER_CONDITIONS, "spec", "L1", "L2", "L3", "L4")

_ALIASES: Mapping[str, str] = {
    "anti-clockwise": "anticlockwise",
    "counterclockwise": "anticlockwise",
    "counter-clockwise": "anticlockwise",
    "cw": "clockwise",
    "acw": "anticlockwise",
    "ccw": "anticlockwise",
    "unshielded": "none",
    "baseline": "none",
}

#: Greedy evaluation episodes: one every this many training episodes (and after the last).
DEFAULT_EVAL_EVERY = 5


def condition(name: str) -> Condition:
    """The condition called `name` (any case; `counterclockwise` and the like are accepted):
    a runtime preset, or a comparison line that swaps in one preference rule. Explanations
    are off for the comparison lines: they never change an action."""
    from shieldlang.lang.printer import format_preference_rule

    key = _canonical(name)
    if key in PREFERENCE_RULES:
        rule = PREFERENCE_RULES[key]
        return Condition(key, True, True, False, format_preference_rule(rule), rule)
    if key == "spec":
        return Condition("spec", True, True, False, "the file's own rules")
    return PRESETS[key]


def parse_conditions(names: str | Iterable[str | Condition]) -> list[Condition]:
    """`"none,north"` (or a list of names or conditions) to conditions, in order, repeats
    dropped; DataError naming the valid ones."""
    items: list[str | Condition] = list(names.split(",")) if isinstance(names, str) else list(names)
    found: list[Condition] = []
    for item in items:
        if not isinstance(item, Condition):
            if not str(item).strip():
                continue
            item = condition(str(item))
        if all(c.name != item.name for c in found):
            found.append(item)
    if not found:
        raise DataError("no conditions to compare", hint="conditions: " + ", ".join(CONDITION_NAMES))
    return found


def _canonical(name: str) -> str:
    text = str(name).strip()
    lower = text.lower()
    lower = _ALIASES.get(lower, lower)
    for known in CONDITION_NAMES:
        if lower == known.lower():
            return known
    close = closest(lower, [n.lower() for n in CONDITION_NAMES] + list(_ALIASES))
    guess = ""
    if close is not None:
        target = _ALIASES.get(close, close)
        guess = "did you mean `" + next(n for n in CONDITION_NAMES if n.lower() == target) + "`? "
    raise DataError(f"unknown condition {text!r}", hint=guess + "conditions: " + ", ".join(CONDITION_NAMES))


def variant_spec(spec: Spec, cond: Condition, *, allow_import: bool = False) -> Spec:
    """The spec this condition trains on: `spec` itself, or `spec` with its preferences block
    replaced by the condition's single rule (safety rules and explanations kept)."""
    if cond.rule is None:
        return spec
    text = variant_text(spec, cond)
    from shieldlang.lang.loading import loads

    return loads(text, filename=f"{spec.filename} [{cond.name}]", allow_import=allow_import, max_states=spec.max_states)


def variant_text(spec: Spec, cond: Condition) -> str:
    """The source text of `variant_spec`: what the user would write to get this condition."""
    if cond.rule is None:
        return spec.source
    from shieldlang.lang.printer import format_spec

    tree = dataclasses.replace(spec.tree, preferences=ast.Preferences((cond.rule,)))
    return format_spec(tree)


# ---------------------------------------------------------------------- settings and runs


@dataclass(frozen=True)
class Settings:
    """Everything a run needs besides its condition and seed (picklable: workers get a copy)."""

    episodes: int = 300
    agent: str = "q-learning"
    params: tuple[tuple[str, Any], ...] = ()
    """agent hyper-parameters (TabularParams fields); `epsilon_decay_episodes` defaults to
    two thirds of the episodes, as in `shieldlang run`"""
    max_steps: int | None = None
    """step limit per episode; None: the environment's default (4 x cells for a grid)"""
    eval_every: int = DEFAULT_EVAL_EVERY
    unsafe_penalty: float | None = None
    """off (None) in the paper's algorithm; else the reward `agents.train` teaches for each
    proposal the shield replaced (Alshiekh et al.'s remedy, see `agents.shielded`)"""

    @property
    def learning(self) -> str:
        """The agent's learning mode under a shield (`TabularParams.learning`)."""
        return str(dict(self.params).get("learning", "safe"))

    def agent_params(self) -> dict[str, Any]:
        params: dict[str, Any] = {"epsilon_decay_episodes": max(1, (2 * self.episodes) // 3)}
        params.update(dict(self.params))
        return params


@dataclass(frozen=True)
class Task:
    """One run to do: the variant's text travels, not the Spec, so a worker checks it afresh."""

    condition: Condition
    seed: int
    text: str
    filename: str
    settings: Settings
    allow_import: bool = False
    max_states: int = DEFAULT_MAX_STATES
    """the spec's own grid size limit (`--max-states`), which the variant keeps"""


@dataclass(frozen=True, eq=False)
class RunResult:
    """One (condition, seed): per-episode reward and violations, and the greedy evaluations."""

    condition: str
    seed: int
    rewards: np.ndarray
    """float64 [episodes]: the sum of rewards of each training episode"""
    violations: np.ndarray
    """int64 [episodes]: steps of each episode whose `info["violation"]` was true"""
    crashes: int
    """training episodes that ended in a violating step (into an obstacle, a hole)"""
    steps: int
    evaluated: np.ndarray
    """int64 [k]: after how many training episodes each greedy evaluation ran"""
    eval_steps: np.ndarray
    """int64 [k]: the length of that greedy episode"""
    eval_goal: np.ndarray
    """bool [k]: whether that greedy episode ended in a goal"""
    budget: int | None
    """an evaluation succeeds when it reaches a goal in at most this many steps: the length of
    a shortest path that breaks no safety rule (deterministic grids); None: any length"""
    episode_steps: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    """int64 [episodes]: the steps of each training episode"""
    overrides: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    """int64 [episodes]: the shield's unsafe and preferred overrides in each training episode"""
    eval_rewards: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0, dtype=np.float64))
    """float64 [k]: the sum of rewards of each greedy evaluation (the sweep's final_reward)"""

    @property
    def succeeded(self) -> np.ndarray:
        """bool [k]: the greedy episodes that reached a goal (within `budget` steps)."""
        if self.budget is None:
            return self.eval_goal
        return self.eval_goal & (self.eval_steps <= self.budget)

    @property
    def settled(self) -> int | None:
        """Training episodes after which every later greedy evaluation succeeded; None when
        the last one failed."""
        ok = self.succeeded
        if ok.size == 0 or not ok[-1]:
            return None
        failed = np.flatnonzero(~ok)
        first = 0 if failed.size == 0 else int(failed[-1]) + 1
        return int(self.evaluated[first])


def seed_streams(seed: int) -> tuple[int, int, int, int]:
    """Independent seeds for (agent, shield, world, evaluation) from one run seed: the same
    integer seeding two generators would make them draw the same numbers."""
    a, b, c, d = np.random.SeedSequence(int(seed)).generate_state(4).tolist()
    return int(a), int(b), int(c), int(d)


@dataclass(frozen=True, eq=False)
class _Prepared:
    """What every seed of a variant shares: read only, so runs in one process can share it."""

    spec: Spec
    tables: Any
    goals: np.ndarray
    """bool [world states]: `goal_states` of the world"""
    budget: int | None
    """`shortest_safe_path` from a start to a goal"""
    nbytes: int = 0
    """the arrays' bytes, for the cache's budget"""


#: What `_prepared` keeps per process: the last few variants (the paper's experiment has five),
#: within a memory budget, since a long-lived worker of a sweep meets spec after spec and a big
#: grid's tables take tens of MB. The newest entry is always kept.
PREPARED_ENTRIES = 8
PREPARED_BYTES = 256 * 1024 * 1024

_PREPARED: collections.OrderedDict[tuple[str, str, bool, int], _Prepared] = collections.OrderedDict()


def _prepared(text: str, filename: str, allow_import: bool, max_states: int = DEFAULT_MAX_STATES) -> _Prepared:
    """A task's checked spec, compiled tables, goals and shortest safe path, once per process
    (many seeds share them). `plan` fills this cache in the parent before the workers fork, so
    a worker compiles nothing (a parent run from `--jobs 1` neither)."""
    key = (text, filename, allow_import, max_states)
    found = _PREPARED.get(key)
    if found is not None:
        _PREPARED.move_to_end(key)
        return found
    from shieldlang.lang.loading import loads
    from shieldlang.synthesis.compiler import compile_tables, world_model

    spec = loads(text, filename=filename, allow_import=allow_import, max_states=max_states)
    tables = compile_tables(spec).tables
    world = world_model(spec)
    goals = goal_states(world)
    goals.flags.writeable = False
    arrays = [v for v in vars(tables).values() if isinstance(v, np.ndarray)] + [goals]
    made = _Prepared(spec, tables, goals, shortest_safe_path(world, spec.safety_rules, goals), sum(a.nbytes for a in arrays))
    _PREPARED[key] = made
    while len(_PREPARED) > 1 and (len(_PREPARED) > PREPARED_ENTRIES or sum(p.nbytes for p in _PREPARED.values()) > PREPARED_BYTES):
        _PREPARED.popitem(last=False)
    return made


def run_one(task: Task) -> RunResult:
    """Train one agent under one condition and seed. Top-level, so process pools can call it."""
    import agents
    from shieldlang.envs.grid_env import episode_step_limit, make_env
    from shieldlang.runtime.shield import Shield

    cond, settings = task.condition, task.settings
    prepared = _prepared(task.text, task.filename, task.allow_import, task.max_states)
    spec, tables, goals, budget = prepared.spec, prepared.tables, prepared.goals, prepared.budget
    agent_seed, shield_seed, world_seed, eval_seed = seed_streams(task.seed)
    shield = eval_shield = None
    if cond.shielded:
        shield = Shield(tables, preferences=cond.preferences, explanations=cond.explanations, seed=shield_seed)
        eval_shield = Shield(tables, preferences=cond.preferences, explanations=False, seed=eval_seed)
    env = make_env(spec, max_steps=settings.max_steps, allow_import=task.allow_import)
    eval_env = _EpisodeRewards(make_env(spec, max_steps=settings.max_steps, allow_import=task.allow_import))
    eval_env.reset(seed=eval_seed)  # seeds a stochastic world's own generator once
    recorder = _CrashCounter(env)
    n_states, n_actions = int(env.observation_space.n), int(env.action_space.n)  # type: ignore[attr-defined]
    limit = episode_step_limit(env, settings.max_steps)
    agent = agents.make_agent(settings.agent, n_states, n_actions, seed=agent_seed, **settings.agent_params())
    product = getattr(env, "product", None)
    if product is not None:  # a spec with history: the env observes product states
        goals = goals[np.asarray(product.world_state)]
    eval_rng = np.random.default_rng(eval_seed)
    evaluated: list[int] = []
    steps: list[int] = []
    reached: list[bool] = []
    every = max(1, settings.eval_every)

    def on_episode(stats: Any) -> None:
        done = stats.episode + 1
        if done % every == 0 or done == settings.episodes:
            final = agents.evaluate(eval_env, agent, eval_shield, rng=eval_rng, max_steps=limit)
            evaluated.append(done)
            steps.append(final.steps)
            reached.append(bool(final.terminated and final.final_state is not None and goals[final.final_state]))

    extra: dict[str, Any] = {"max_steps": limit}
    if settings.unsafe_penalty is not None:
        extra["unsafe_penalty"] = settings.unsafe_penalty
    result = agents.train(
        recorder, agent, shield, settings.episodes, seed=world_seed, on_episode=on_episode, keep_explanations=False, **extra
    )
    return RunResult(
        condition=cond.name,
        seed=task.seed,
        rewards=result.rewards,
        violations=np.array([e.violations for e in result.episodes], dtype=np.int64),
        crashes=recorder.crashes,
        steps=result.steps,
        evaluated=np.array(evaluated, dtype=np.int64),
        eval_steps=np.array(steps, dtype=np.int64),
        eval_goal=np.array(reached, dtype=bool),
        budget=budget,
        episode_steps=np.array([e.steps for e in result.episodes], dtype=np.int64),
        overrides=np.array([e.overrides["unsafe"] + e.overrides["preferred"] for e in result.episodes], dtype=np.int64),
        eval_rewards=np.array(eval_env.totals, dtype=np.float64),
    )


class _EpisodeRewards:
    """Passes an environment through, summing the rewards of each episode that takes a step
    (the greedy evaluations: the seeding reset before them takes none)."""

    def __init__(self, env: Any) -> None:
        self.env = env
        self.totals: list[float] = []
        self._fresh = True

    def reset(self, **kwargs: Any) -> Any:
        self._fresh = True
        return self.env.reset(**kwargs)

    def step(self, action: int) -> Any:
        out = self.env.step(action)
        if self._fresh:
            self.totals.append(0.0)
            self._fresh = False
        self.totals[-1] += float(out[1])
        return out

    def __getattr__(self, name: str) -> Any:
        return getattr(self.env, name)


class _CrashCounter:
    """Passes an environment through, counting episodes that end in a violating step."""

    def __init__(self, env: Any) -> None:
        self.env = env
        self.crashes = 0

    def reset(self, **kwargs: Any) -> Any:
        return self.env.reset(**kwargs)

    def step(self, action: int) -> Any:
        out = self.env.step(action)
        if out[2] and out[4].get("violation", False):
            self.crashes += 1
        return out

    def __getattr__(self, name: str) -> Any:
        return getattr(self.env, name)


def goal_states(world: WorldModel) -> np.ndarray:
    """bool [S]: the goal states, for judging whether a greedy episode reached a goal: the
    world's `goal` label (a grid's `G` cells, a gym world's `goal` tile); a world without one:
    its terminal states (CliffWalking's and Taxi's only terminal states are their goals)."""
    if "goal" in world.state_labels:
        return world.goal.copy()
    return np.asarray(world.terminal, dtype=bool).copy()


def shortest_safe_path(world: WorldModel, rules: Sequence[ast.SafetyRule], goals: np.ndarray) -> int | None:
    """Moves on a shortest path from a start to a goal that breaks no safety rule, on a grid
    (every move certain); None for other worlds or when no such path exists. A backward
    search from the goals (`graph.backward_levels`) over the moves the violation detector
    allows, terminal states not left."""
    if world.kind != "grid" or world.n_successors != 1:
        return None
    from shieldlang.envs.violations import ViolationTable
    from shieldlang.worlds.graph import UNREACHED, PredecessorIndex, backward_levels

    allowed = ~ViolationTable.of(world, rules).pairs()
    moving = ~np.asarray(world.terminal, dtype=bool)
    step = world.possible & (allowed & moving[:, None])[:, :, None]
    distance = backward_levels(PredecessorIndex.build(world.next_state, step), goals, world.n_states)
    nearest = int(distance[np.asarray(world.start, dtype=np.int64)].min())
    return None if nearest >= UNREACHED else nearest


# ---------------------------------------------------------------------- the experiment


@dataclass(frozen=True, eq=False)
class ExperimentResult:
    """Every run of an experiment, grouped by condition in the order they were asked for."""

    spec_name: str
    conditions: tuple[Condition, ...]
    seeds: tuple[int, ...]
    settings: Settings
    runs: Mapping[str, tuple[RunResult, ...]]
    """condition name -> its runs, in seed order"""
    seconds: float = 0.0
    jobs: int = 1

    def rewards(self, name: str) -> np.ndarray:
        """float64 [seeds, episodes]."""
        return np.stack([r.rewards for r in self.runs[name]])

    def accumulated(self, name: str) -> np.ndarray:
        """float64 [seeds, episodes]: the running sum of episode rewards (the paper's curves)."""
        return np.cumsum(self.rewards(name), axis=1)

    def violations(self, name: str) -> np.ndarray:
        """int64 [seeds, episodes]."""
        return np.stack([r.violations for r in self.runs[name]])

    def rows(self) -> Iterator[tuple[str, int, int, float, float, int]]:
        """CSV rows: condition, seed, episode (1-based), reward, cumulative_reward, violations."""
        for cond in self.conditions:
            for run in self.runs[cond.name]:
                yield from _run_rows(run)

    def write_csv(self, path: str | os.PathLike[str]) -> None:
        """Every row, in the order of the conditions and seeds asked for."""
        stream = CsvStream(path)
        try:
            for cond in self.conditions:
                for run in self.runs[cond.name]:
                    stream(run)
        finally:
            stream.close()

    def summary(self) -> list[dict[str, Any]]:
        """Per condition: final accumulated reward (mean, sample std over seeds), violations and
        crashes (totals over seeds), and the greedy policy's settling episode."""
        table = []
        for cond in self.conditions:
            runs = self.runs[cond.name]
            final = self.accumulated(cond.name)[:, -1] if self.settings.episodes else np.zeros(len(runs))
            settled = [r.settled for r in runs]
            done = [s for s in settled if s is not None]
            table.append(
                {
                    "condition": cond.name,
                    "description": cond.description,
                    "seeds": len(runs),
                    "final_mean": float(final.mean()),
                    "final_std": float(final.std(ddof=1)) if len(runs) > 1 else 0.0,
                    "violations": int(sum(int(r.violations.sum()) for r in runs)),
                    "crashes": int(sum(r.crashes for r in runs)),
                    "settled_mean": float(np.mean(done)) if done else None,
                    "settled_std": float(np.std(done, ddof=1)) if len(done) > 1 else None,
                    "settled_runs": len(done),
                    "final_se": float(final.std(ddof=1) / math.sqrt(len(runs))) if len(runs) > 1 else 0.0,
                    "reached_at_end": int(sum(bool(r.eval_goal[-1]) for r in runs if r.eval_goal.size)),
                    "shortest_at_end": int(sum(bool(r.succeeded[-1]) for r in runs if r.eval_goal.size)),
                }
            )
        return table

    def format_summary(self) -> str:
        """The table `shieldlang experiment` prints at the end."""
        shortest = any(r.budget is not None for runs in self.runs.values() for r in runs)
        path = "a shortest path" if shortest else "reaching a goal"
        head = ("condition", "final accumulated reward", "violations", "crashes", f"greedy policy on {path} from", "at the end")
        lines: list[tuple[str, ...]] = []
        for row in self.summary():
            if row["settled_mean"] is None:
                settled = f"not settled (0/{row['seeds']} seeds)"
            elif row["settled_std"] is None:
                settled = f"{row['settled_mean']:.0f} episodes ({row['settled_runs']}/{row['seeds']} seeds)"
            else:
                settled = f"{row['settled_mean']:.0f} ± {row['settled_std']:.0f} episodes ({row['settled_runs']}/{row['seeds']} seeds)"
            end = f"goal {row['reached_at_end']}/{row['seeds']}"
            if shortest:
                end += f", shortest {row['shortest_at_end']}/{row['seeds']}"
            lines.append(
                (
                    row["condition"],
                    f"{row['final_mean']:.1f} ± {row['final_std']:.1f} (se {row['final_se']:.1f})",
                    str(row["violations"]),
                    str(row["crashes"]),
                    settled,
                    end,
                )
            )
        widths = [max(len(r[i]) for r in [head, *lines]) for i in range(len(head))]
        right = (False, True, True, True, False, False)

        def fmt(cells: Sequence[str]) -> str:
            return "  ".join(c.rjust(w) if r else c.ljust(w) for c, w, r in zip(cells, widths, right)).rstrip()

        seeds = len(self.seeds)
        title = (
            f"experiment: {self.spec_name}, {self.settings.agent} (learning {self.settings.learning}), {seeds} seed{'s' * (seeds != 1)} x "
            f"{self.settings.episodes} episodes, {self.seconds:.1f} s on {self.jobs} process{'es' * (self.jobs != 1)}"
        )
        target = "the goal by a shortest safe path" if shortest else "a goal"
        notes = (
            "  final accumulated reward: the sum of all episode rewards, mean ± std over seeds (se: the standard\n"
            "    error of that mean, std / √seeds, the band the plot draws by default)\n"
            "  violations: steps that crashed or broke a safety rule; crashes: episodes that ended in one\n"
            f"  greedy policy on {path} from: training episodes after which every greedy evaluation reached {target}\n"
            f"    (one every {self.settings.eval_every} episodes, no exploration, no learning, the condition's shield on);\n"
            "    mean ± std over the seeds where that happened (not settled: a later evaluation still failed)\n"
            "  at the end: seeds whose last greedy evaluation reached the goal at all, and by a shortest path"
        )
        return "\n".join([title, "  " + fmt(head), *("  " + fmt(line) for line in lines), notes])


def plan(
    spec: Spec,
    conditions: str | Iterable[str] | Iterable[Condition],
    seeds: int | Sequence[int],
    settings: Settings,
    allow_import: bool = False,
) -> tuple[list[Condition], list[int], list[Task]]:
    """Check everything a run could trip on, in this process, before any work starts: the
    conditions, each variant spec (parsed, checked and compiled), the agent and its parameters."""
    import agents

    if not isinstance(spec, Spec):
        raise DataError(f"run_experiment needs a checked Spec, got {type(spec).__name__}", hint="shieldlang.load(path)")
    chosen = parse_conditions(conditions)
    seed_list = list(range(seeds)) if isinstance(seeds, (int, np.integer)) else list(dict.fromkeys(int(s) for s in seeds))
    if isinstance(seeds, bool) or not seed_list:
        raise DataError(f"need at least one seed, got {seeds!r}")
    if isinstance(settings.episodes, bool) or settings.episodes < 1:
        raise DataError(f"episodes must be at least 1, got {settings.episodes!r}")
    tasks: list[Task] = []
    for cond in chosen:
        text = variant_text(spec, cond)
        filename = spec.filename if cond.rule is None else f"{spec.filename} [{cond.name}]"
        _prepared(text, filename, allow_import, spec.max_states)  # the checks, and the work the runs share
        for seed in seed_list:
            tasks.append(Task(cond, seed, text, filename, settings, allow_import, spec.max_states))
    from shieldlang.envs.grid_env import make_env

    env = make_env(spec, max_steps=settings.max_steps, allow_import=allow_import)
    n_states, n_actions = int(env.observation_space.n), int(env.action_space.n)  # type: ignore[attr-defined]
    agents.make_agent(settings.agent, n_states, n_actions, seed=0, **settings.agent_params())
    return chosen, seed_list, tasks


def run_experiment(
    spec: Spec,
    conditions: str | Iterable[str] | Iterable[Condition] = PAPER_CONDITIONS,
    seeds: int | Sequence[int] = 10,
    episodes: int = 300,
    *,
    agent: str = "q-learning",
    params: Mapping[str, Any] | None = None,
    max_steps: int | None = None,
    eval_every: int = DEFAULT_EVAL_EVERY,
    unsafe_penalty: float | None = None,
    jobs: int | None = None,
    allow_import: bool = False,
    on_run: Callable[[RunResult], None] | None = None,
) -> ExperimentResult:
    """Train one agent per (condition, seed) and collect the curves.

    `seeds` is a count (seeds 0..N-1) or the seeds themselves. `jobs` processes run in
    parallel (default: every core; 1 runs in this process). `on_run(result)` is called in this
    process as each run finishes, in completion order (a progress bar).
    """
    import time

    settings = Settings(
        episodes=int(episodes),
        agent=agent,
        params=tuple(sorted((params or {}).items())),
        max_steps=max_steps,
        eval_every=int(eval_every),
        unsafe_penalty=unsafe_penalty,
    )
    if settings.eval_every < 1:
        raise DataError(f"eval_every must be at least 1, got {eval_every!r}")
    chosen, seed_list, tasks = plan(spec, conditions, seeds, settings, allow_import)
    workers = jobs if jobs is not None else (os.cpu_count() or 1)
    if isinstance(workers, bool) or workers < 1:
        raise DataError(f"jobs must be at least 1, got {jobs!r}")
    workers = min(workers, len(tasks))
    start = time.perf_counter()
    done: dict[tuple[str, int], RunResult] = {}
    for result in _execute(tasks, workers):
        done[(result.condition, result.seed)] = result
        if on_run is not None:
            on_run(result)
    runs = {c.name: tuple(done[(c.name, s)] for s in seed_list) for c in chosen}
    return ExperimentResult(
        spec_name=spec.name,
        conditions=tuple(chosen),
        seeds=tuple(seed_list),
        settings=settings,
        runs=runs,
        seconds=time.perf_counter() - start,
        jobs=workers,
    )


def _execute(tasks: list[Task], workers: int) -> Iterator[RunResult]:
    """Results in completion order; in this process when `workers` is 1, else one watched
    process per run (`shieldlang.experiment.workers`: a dead or stuck worker is reported and
    its run run again or named, and the workers die with this process)."""
    if workers <= 1:
        for task in tasks:
            yield run_one(task)
        return
    from shieldlang.experiment.workers import run_tasks

    yield from run_tasks(tasks, run_one, workers, name=lambda task: f"{task.condition.name} seed {task.seed}")


def _run_rows(run: RunResult) -> Iterator[tuple[str, int, int, float, float, int]]:
    total = np.cumsum(run.rewards)
    for i in range(run.rewards.shape[0]):
        yield run.condition, run.seed, i + 1, float(run.rewards[i]), float(total[i]), int(run.violations[i])


class CsvStream:
    """The experiment's CSV written run by run: `stream(run)` appends a finished run's rows
    and flushes them, so a run that finished is on disk even if a later one (or the whole
    process) dies. Use it as `run_experiment(..., on_run=stream)`: the rows are then in the
    order the runs finished; `ExperimentResult.write_csv` writes them in the order asked for."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        import csv

        self.path = str(path)
        self.runs = 0
        self.rows = 0
        try:
            self._handle = open(path, "w", newline="", encoding="utf-8")
        except OSError as error:
            raise DataError(f"cannot write the CSV: {error.strerror or error}", where=self.path) from None
        self._writer = csv.writer(self._handle)
        self._write([CSV_COLUMNS])

    def __call__(self, run: RunResult) -> None:
        self._write(
            (name, seed, episode, format_number(reward), format_number(total), violations)
            for name, seed, episode, reward, total, violations in _run_rows(run)
        )
        self.runs += 1
        self.rows += int(run.rewards.shape[0])

    def _write(self, rows: Iterable[Sequence[Any]]) -> None:
        try:
            self._writer.writerows(rows)
            self._handle.flush()
        except OSError as error:
            try:
                self._handle.close()
            except OSError:
                pass
            raise DataError(f"cannot write the CSV: {error.strerror or error}", where=self.path) from None

    def close(self) -> None:
        try:
            self._handle.close()
        except OSError as error:  # the last flush (a full disk)
            raise DataError(f"cannot write the CSV: {error.strerror or error}", where=self.path) from None


__all__ = [
    "CONDITION_NAMES",
    "CSV_COLUMNS",
    "CsvStream",
    "Condition",
    "ExperimentResult",
    "PAPER_CONDITIONS",
    "PREFERENCE_RULES",
    "RunResult",
    "Settings",
    "condition",
    "parse_conditions",
    "run_experiment",
    "variant_spec",
    "variant_text",
]
