"""The training loop: episodes of agent, optional shield and environment, with statistics.

    result = train(env, agent, shield, episodes=200, seed=0)
    result.total_reward, result.violations, result.overrides, result.explanations
    final = evaluate(env, agent, shield)        # one greedy episode, no learning

Per episode (`EpisodeStats`): reward, steps, violations (the number of steps whose
`info["violation"]` was true), the shield's overrides by kind and by rule, and the decisions
that carried an explanation (render them with `decision.explanation`). Two hooks:
`on_episode(stats)` after every episode (a progress bar) and `on_explanation(decision, episode,
step)` for every decision with an explanation due, as it happens (printing them).

Order of work in one step: the agent proposes, the shield decides (what
`agents.ShieldedAgent` does, through `Shield.decider`, which reads the agent's Q-values only
when the decision compares them; the loop settles the same decisions from the shield's plans,
`Shield.step_plans`, without a call in most steps), the executed action goes to the
environment, the agent learns from the executed action. For on-policy agents
(`agent.on_policy`, SARSA) the next action is chosen, through the shield, before the update
and passed as `next_action`. At truncation off-policy targets still bootstrap: only
`terminated` ends the return.
"""

from __future__ import annotations

import functools
import math
import sys
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from agents.base import EpsilonGreedyAgent, TabularAgent, float_pairs, greedy_action
from agents.shielded import ShieldedAgent, bound_decider
from shieldlang.runtime.shield import Decision, Shield

OnEpisode = Callable[["EpisodeStats"], None]
OnExplanation = Callable[[Decision, int, int], None]
Decide = Callable[[int, int], Decision]
Plans = dict[int, tuple[Any, ...]]
Values = Callable[[int, int, int], tuple[float, float]]

#: A plan only `decide` can settle (see `_player`).
_ASK: Any = object()

#: The step limit of `evaluate` episodes (a greedy policy may circle for ever).
EVALUATION_STEPS = 10_000

#: The override kinds counted (a "kept" decision is no override).
OVERRIDE_KINDS: tuple[str, ...] = ("unsafe", "preferred", "no_safe_action")


@dataclass
class EpisodeStats:
    """What happened in one episode."""

    episode: int
    reward: float = 0.0
    steps: int = 0
    violations: int = 0
    overridden: list[Decision] = field(default_factory=list)
    """the shield's non-kept decisions, in order (counted by `overrides`, on first read)"""
    explanations: list[Decision] = field(default_factory=list)
    """the decisions that carried an explanation, in order"""
    terminated: bool = False
    truncated: bool = False
    epsilon: float | None = None
    final_state: int | None = None
    """the state the episode ended in (a goal? `evaluate` callers check)"""

    @functools.cached_property
    def overrides(self) -> Counter[str]:
        """Decisions by kind: unsafe, preferred, no_safe_action (kept ones are not counted)."""
        return Counter(d.kind for d in self.overridden)

    @functools.cached_property
    def overrides_by_rule(self) -> Counter[str]:
        """Unsafe and preferred overrides by the canonical text of the rule responsible."""
        by_rule: Counter[str] = Counter()
        for decision, count in Counter(self.overridden).items():
            text = decision.rule_text if decision.kind != "no_safe_action" else None
            if text is not None:
                by_rule[text] += count
        return by_rule

    @property
    def explanation_texts(self) -> list[str]:
        return [d.explanation for d in self.explanations if d.explanation is not None]

    @property
    def n_explanations(self) -> int:
        return len(self.explanations)

    def summary(self) -> dict[str, Any]:
        """The episode as `run --summary-json` reports its final one (the studio's page too)."""
        return {
            "reward": self.reward,
            "steps": self.steps,
            "reached_terminal": self.terminated,
            "violations": self.violations,
            "overrides": sum(self.overrides[k] for k in ("unsafe", "preferred")),
            "explanations": self.n_explanations,
        }


@dataclass
class TrainResult:
    """All episodes of a run, and their totals."""

    episodes: list[EpisodeStats]

    @property
    def rewards(self) -> np.ndarray:
        return np.array([e.reward for e in self.episodes], dtype=np.float64)

    @property
    def total_reward(self) -> float:
        return float(sum(e.reward for e in self.episodes))

    @property
    def steps(self) -> int:
        return sum(e.steps for e in self.episodes)

    @property
    def violations(self) -> int:
        return sum(e.violations for e in self.episodes)

    @property
    def overrides(self) -> Counter[str]:
        total: Counter[str] = Counter()
        for e in self.episodes:
            total.update(e.overrides)
        return total

    @property
    def overrides_by_rule(self) -> Counter[str]:
        total: Counter[str] = Counter()
        for e in self.episodes:
            total.update(e.overrides_by_rule)
        return total

    @property
    def explanations(self) -> int:
        return sum(e.n_explanations for e in self.episodes)

    def summary(self) -> dict[str, Any]:
        """The JSON-able summary `shieldlang run --summary-json` writes (docs/runtime.md)."""
        return summarize(self.episodes)


def summarize(episodes: list[EpisodeStats]) -> dict[str, Any]:
    overrides: Counter[str] = Counter()
    by_rule: Counter[str] = Counter()
    explained: Counter[str] = Counter()
    for e in episodes:
        overrides.update(e.overrides)
        by_rule.update(e.overrides_by_rule)
        explained.update(d.explanation_kind for d in e.explanations if d.explanation_kind)
    return {
        "episodes": len(episodes),
        "steps": sum(e.steps for e in episodes),
        "total_reward": float(sum(e.reward for e in episodes)),
        "violations": sum(e.violations for e in episodes),
        "overrides": {
            "total": overrides["unsafe"] + overrides["preferred"],
            "by_kind": {kind: overrides[kind] for kind in OVERRIDE_KINDS},
            "by_rule": dict(sorted(by_rule.items())),
        },
        "explanations": sum(explained.values()),
        "explanations_by_kind": {kind: explained[kind] for kind in ("unsafe", "preferred", "blocked")},
    }


def _proposer(agent: TabularAgent, greedy: bool, rng: np.random.Generator | None = None) -> Callable[[int], int]:
    """The agent's proposal function: `act`, or its greedy choice for evaluation episodes
    (ties broken from `rng` when given, so an evaluation leaves the agent's own generator
    alone; the agents of this package take it, an agent of one's own uses its `greedy`)."""
    if not greedy:
        return agent.act
    chooser = getattr(agent, "greedy", None)
    if rng is not None and isinstance(agent, (EpsilonGreedyAgent, ShieldedAgent)):
        return functools.partial(agent.greedy, rng=rng)
    if chooser is not None:
        return chooser  # type: ignore[no-any-return]
    fallback = rng or np.random.default_rng(0)
    return lambda state: greedy_action(np.asarray(agent.q_values(state)), fallback)


def prepare(agent: TabularAgent, shield: Shield | None) -> None:
    """Tell the agent the shield it learns under (`agent.use_shield`, when it has one)."""
    if shield is None:
        return
    use = getattr(agent, "use_shield", None)
    if use is not None:
        use(shield)


def _check_penalty(unsafe_penalty: float | None) -> None:
    if unsafe_penalty is None:
        return
    from shieldlang.errors import DataError

    if isinstance(unsafe_penalty, bool) or not isinstance(unsafe_penalty, (int, float, np.integer, np.floating)):
        raise DataError(f"unsafe_penalty must be a number, got {unsafe_penalty!r}", hint="e.g. --unsafe-penalty -10")
    if not math.isfinite(float(unsafe_penalty)):
        raise DataError(f"unsafe_penalty must be a finite number, got {unsafe_penalty!r}", hint="e.g. --unsafe-penalty -10")


def _not_finite_reward(episode: int, total: float) -> Exception:
    from shieldlang.errors import DataError

    return DataError(
        f"episode {episode + 1}: the rewards add up to {total}, not a finite number",
        hint="a reward of the spec or the environment is infinite or not a number (is one written as 1e309?)",
    )


def _decider(agent: TabularAgent, shield: Shield | None) -> Decide | None:
    """The shield's per-step call (`agents.shielded.bound_decider`), built once per run."""
    return None if shield is None else bound_decider(agent, shield)


def _plans(agent: TabularAgent, shield: Shield | None) -> tuple[Plans, Values | None, Callable[[], float] | None]:
    """What the loop settles itself instead of calling `decide`: the shield's plans
    (`Shield.step_plans`), the agent's Q-values it compares (`agents.base.float_pairs`, the
    values `Shield.decider` reads) and the shield's draw for random replacements. No plans for
    a shield-like object of another kind or a subclass with a `decider` of its own (the loop
    calls it every step); no values for an agent of another kind (the loop asks `decide`
    whenever a step compares Q-values or draws: `decide` checks what `q_values` gives)."""
    if not isinstance(shield, Shield) or type(shield).decider is not Shield.decider:
        return {}, None, None
    return shield.step_plans(), float_pairs(agent), shield.draw


def run_episode(
    env: Any,
    agent: TabularAgent,
    shield: Shield | None = None,
    *,
    episode: int = 0,
    learn: bool = True,
    greedy: bool = False,
    seed: int | None = None,
    on_explanation: OnExplanation | None = None,
    keep_explanations: bool = True,
    unsafe_penalty: float | None = None,
    max_steps: int | None = None,
    rng: np.random.Generator | None = None,
) -> EpisodeStats:
    """Play one episode; learn from it unless `learn=False`; propose greedily if `greedy`
    (ties broken from `rng` when given). `unsafe_penalty`: see `agents.shielded` (off by
    default). `max_steps`: truncate the episode after that many steps, whatever the env's own
    limit (None: the env decides)."""
    _check_penalty(unsafe_penalty)
    if learn:
        prepare(agent, shield)
    play = _player(
        env,
        agent,
        _proposer(agent, greedy, rng),
        _decider(agent, shield),
        shield,
        learn,
        greedy,
        on_explanation,
        keep_explanations,
        unsafe_penalty if learn else None,
        max_steps,
    )
    return play(episode, seed)


def _player(
    env: Any,
    agent: TabularAgent,
    propose: Callable[[int], int],
    decide: Decide | None,
    shield: Shield | None,
    learn: bool,
    greedy: bool,
    on_explanation: OnExplanation | None,
    keep_explanations: bool,
    unsafe_penalty: float | None,
    max_steps: int | None,
) -> Callable[[int, int | None], EpisodeStats]:
    """`play(episode, seed)`, which plays one episode of a run.

    A step is the env's `step`, the agent's proposal (through the shield when there is one)
    and the agent's `update`; everything else is hoisted out of the loop, and what is the same
    in every episode (bound methods, the agent's kind, the step limit) is looked up here, once
    per run: with episodes of ten steps, per-episode work counts as much as per-step work.
    Without a shield the proposal is the agent's own `act`, called directly; with one, the
    choice is `ShieldedAgent.act` written out, and a kept decision without an explanation
    records nothing. The choice is `decide`'s, settled in the loop from the shield's plans
    (`Shield.step_plans`, see `_plans`), because a call costs more than all the rest of the
    shield's share of a step: a proposal kept whatever the Q-values (most steps) is executed
    as it is, an unsafe one replaced at random with the shield's own draw, and where the safe
    preferred action competes the loop compares the two Q-values itself. `decide` is called
    only in a state the shield has not decided in yet (and for the errors it raises)."""
    on_policy = bool(getattr(agent, "on_policy", False))
    reset, step = env.reset, env.step
    update = agent.update
    end_episode = getattr(agent, "end_episode", None) if learn else None
    learn_first, learn_after = learn and not on_policy, learn and on_policy
    limit = sys.maxsize if max_steps is None else max_steps
    plans, values, draw = _plans(agent, shield)

    def play(episode: int, seed: int | None) -> EpisodeStats:
        epsilon = None if greedy else getattr(agent, "epsilon", None)
        overridden: list[Decision] = []  # the shield's non-kept decisions (cached objects)
        explanations: list[Decision] = []
        steps = 0
        total = 0.0
        violations = 0
        state = action = 0
        next_action: int | None
        reward = 0.0
        terminated = truncated = False
        observation, _ = reset(seed=seed)
        next_state = int(observation)
        while True:
            # 1. Choose in the state reached: `ShieldedAgent.act`, written out.
            proposed = next_action = propose(next_state)
            if decide is not None:
                try:  # what `decide` would do (`Shield.step_plans`): None, keep it silently (most steps)
                    plan = plans[next_state][proposed] if proposed.__class__ is int else _ASK
                except (KeyError, IndexError):  # a state the shield has not decided in yet
                    plan = _ASK
                if plan is not None:
                    if values is not None:  # settled here, as `decide` would
                        if plan.__class__ is list:  # an unsafe proposal: a safe action at random, the shield's draw
                            plan = plan[int(draw() * len(plan))]  # type: ignore[misc]  # not None with `values`
                        if plan.__class__ is tuple:  # the safe preferred action against the action so far
                            preferred, current, swapped, kept = plan
                            better, worse = values(next_state, preferred, current)
                            if better < worse:
                                plan = kept
                            elif better >= worse:
                                plan = swapped
                            else:  # a NaN, which `decide` refuses (the same comparison)
                                plan = decide(next_state, current)
                    if plan is not None:  # a decision to record: an override or an explanation
                        decision = plan if plan.__class__ is Decision else decide(next_state, proposed)
                        next_action = decision.action
                        if decision.kind != "kept":
                            overridden.append(decision)
                            if unsafe_penalty is not None and decision.kind == "unsafe":
                                update(next_state, proposed, unsafe_penalty, next_state, True)
                        if decision.explanation_kind is not None:
                            if keep_explanations:
                                explanations.append(decision)
                            if on_explanation is not None:
                                on_explanation(decision, episode, steps)
            # 2. On-policy: learn from the last step, towards the action just chosen.
            if learn_after and steps:
                update(state, action, reward, next_state, terminated, next_action)
            # 3. Step.
            state, action = next_state, next_action
            observation, reward, terminated, truncated, info = step(action)
            next_state = observation if observation.__class__ is int else int(observation)
            reward = float(reward)
            steps += 1
            total += reward
            if info.get("violation", False):
                violations += 1
            if terminated or truncated or steps >= limit:
                truncated = truncated or not terminated  # the limit truncates an episode that did not end
                next_action = None
                if on_policy and not terminated:  # SARSA bootstraps from the action it would take next
                    proposed = propose(next_state)
                    next_action = proposed if decide is None else decide(next_state, proposed).action  # not recorded
                if learn:
                    update(state, action, reward, next_state, terminated, next_action)  # the executed action
                break
            # 4. Off-policy: learn from the step before choosing (the choice may read the value just learnt).
            if learn_first:
                update(state, action, reward, next_state, terminated, None)
        if not math.isfinite(total):
            raise _not_finite_reward(episode, total)
        if end_episode is not None:
            end_episode()
        return EpisodeStats(
            episode,
            total,
            steps,
            violations,
            overridden,
            explanations,
            bool(terminated),
            bool(truncated),
            epsilon,
            next_state,  # an episode has at least one step
        )

    return play


def train(
    env: Any,
    agent: TabularAgent,
    shield: Shield | None = None,
    episodes: int = 100,
    *,
    seed: int | None = None,
    learn: bool = True,
    on_episode: OnEpisode | None = None,
    on_explanation: OnExplanation | None = None,
    keep_explanations: bool = True,
    unsafe_penalty: float | None = None,
    max_steps: int | None = None,
) -> TrainResult:
    """Run `episodes` episodes (the env is seeded once, at the first reset, with `seed`).
    `unsafe_penalty`: see `agents.shielded` (off by default: learn from executed actions only).
    `max_steps`: a step limit per episode on top of the env's own (None: the env's only)."""
    if isinstance(episodes, bool) or not isinstance(episodes, (int, np.integer)) or episodes < 0:
        from shieldlang.errors import DataError

        raise DataError(f"episodes must be a non-negative integer, got {episodes!r}")
    _check_penalty(unsafe_penalty)
    if learn:
        prepare(agent, shield)
    history: list[EpisodeStats] = []
    propose = _proposer(agent, False)
    decide = _decider(agent, shield)
    play = _player(
        env,
        agent,
        propose,
        decide,
        shield,
        learn,
        False,
        on_explanation,
        keep_explanations,
        unsafe_penalty if learn else None,
        max_steps,
    )
    for index in range(int(episodes)):
        stats = play(index, seed if index == 0 else None)
        history.append(stats)
        if on_episode is not None:
            on_episode(stats)
    return TrainResult(history)


def evaluate(
    env: Any,
    agent: TabularAgent,
    shield: Shield | None = None,
    *,
    episode: int = -1,
    seed: int | None = None,
    on_explanation: OnExplanation | None = None,
    max_steps: int | None = EVALUATION_STEPS,
    rng: np.random.Generator | None = None,
) -> EpisodeStats:
    """One greedy episode without learning (the agent's current policy, shielded if given):
    the one greedy-episode loop, which `shieldlang run`, `shieldlang experiment` and the
    learning benchmark all play. `rng` breaks ties between equal Q-values (default: the
    agent's own generator); `stats.final_state` is where it ended.

    A greedy policy in a deterministic world can walk in a circle for ever, and not every env
    has a step limit of its own, so this one stops after `max_steps` (default 10 000)."""
    return run_episode(
        env,
        agent,
        shield,
        episode=episode,
        learn=False,
        greedy=True,
        seed=seed,
        on_explanation=on_explanation,
        max_steps=max_steps,
        rng=rng,
    )
