"""Runtime benchmarks: one decision, a batch of decisions, and shielded training throughput.

    python benchmarks/bench_runtime.py          # prints the rows
    run() -> list[dict]                        # what benchmarks/run.py collects

Every figure is the best of several repeats, timed in CPU time of this process
(`time.process_time`): on a shared machine that is what other people's jobs disturb least.
The shielded and unshielded training runs alternate, so both see the same conditions.

The shielded run learns differently (its agent never executes unsafe actions, so it keeps
proposing them and the shield keeps overriding): part of its cost is the agent's own. The last
row isolates the shield: a shield that decides every step but never overrides one, so that the
two runs learn exactly the same. `run.step` + `run.decide` (a shield with history) is timed on
its longest path. Targets (docs/design.md, "Performance"): a kept decision <= 2 us, a run's step and decision <= 2 us, decide_batch
>= 100 M decisions/s, shielded Q-learning >= 0.85x the steps/s of the same loop unshielded.
"""

from __future__ import annotations

import sys
import time
import timeit
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import agents  # noqa: E402
import shieldlang  # noqa: E402
from shieldlang.envs.grid_env import make_env  # noqa: E402
from shieldlang.lang.loading import load_builtin  # noqa: E402

REPEATS = 5


def _spec() -> Any:
    return load_builtin("paper")


def bench_decide(shield: Any) -> list[dict[str, Any]]:
    """A kept proposal on the longest kept path: the state has a safe preferred action that
    loses the Q-value comparison, so every lookup and the comparison run. Timed for `decide`
    and for `decider`, the training loop's form (which then calls the agent's `q_values`)."""
    preferred = np.asarray(shield.preferred)
    safe = np.asarray(shield.safe)
    state, proposed = next(
        (s, a)
        for s in range(shield.n_states)
        for a in range(shield.n_actions)
        if preferred[s] >= 0 and a != preferred[s] and safe[s, a] and safe[s, preferred[s]]
    )
    agent = agents.QLearning(shield.n_states, shield.n_actions, seed=0)
    agent.q[state, proposed] = 1.0
    q = agent.q_values(state)
    decide = shield.decider(agent.q_values)
    assert shield.decide(state, proposed, q).kind == "kept" and decide(state, proposed).kind == "kept"
    number = 200_000
    rows = []
    for figure, call in (
        ("decide, kept action (per call)", lambda: shield.decide(state, proposed, q)),
        ("decider (the training loop's form), kept action, Q-values read", lambda: decide(state, proposed)),
    ):
        timer = timeit.Timer(call, timer=time.process_time)
        best = min(timer.repeat(number=number, repeat=REPEATS)) / number
        rows.append({"benchmark": "runtime", "figure": figure, "value": round(best * 1e6, 3), "unit": "us", "target": "<= 2"})
    return rows


def bench_batch(shield: Any, n: int = 1_000_000) -> list[dict[str, Any]]:
    """A million random rows with Q-values: on one thread in CPU time (what a core does), and
    with the default threads (every core) in wall time (what a caller waits), best of 9."""
    rng = np.random.default_rng(0)
    states = rng.integers(0, shield.n_states, n)
    proposed = rng.integers(0, shield.n_actions, n)
    q = rng.standard_normal((n, shield.n_actions))
    shield.decide_batch(states, proposed, q)
    rows = []
    for figure, threads, clock in (
        ("decide_batch throughput, one thread, CPU time (1M random rows, Q-values given)", 1, time.process_time),
        ("decide_batch throughput, every core, wall time (1M random rows, Q-values given)", None, time.perf_counter),
    ):
        best = float("inf")
        for _ in range(9):
            start = clock()
            shield.decide_batch(states, proposed, q, threads=threads)
            best = min(best, clock() - start)
        rows.append(
            {"benchmark": "runtime", "figure": figure, "value": round(n / best / 1e6, 1), "unit": "M decisions/s", "target": ">= 100"}
        )
    return rows


def _training_rate(env: Any, shield: Any, episodes: int, seed: int) -> float:
    agent = agents.QLearning(env.observation_space.n, env.action_space.n, seed=seed)
    start = time.process_time()
    result = agents.train(env, agent, shield, episodes, seed=seed)
    return result.steps / (time.process_time() - start)


def _permissive(shield: Any) -> Any:
    """The same shield with every action safe and no preferences: it decides every step but
    never changes one, so the agent learns exactly what it would unshielded."""
    from shieldlang.runtime.shield import Shield
    from shieldlang.tables.compiled import CompiledTables

    t = shield.tables
    return Shield(
        CompiledTables(
            safe=np.ones_like(t.safe),
            winning=np.ones_like(t.winning),
            preferred=np.full_like(t.preferred, -1),
            preference_rule=np.full_like(t.preference_rule, -1),
            violation=np.full_like(t.violation, -1),
            violation_state=np.full_like(t.violation_state, -1),
            terminal=t.terminal,
            meta=t.meta,
        ),
        seed=0,
    )


def bench_training(spec: Any, episodes: int = 1000) -> list[dict[str, Any]]:
    env = make_env(spec)
    shield = shieldlang.compile(spec, preferences=True, explanations=True, seed=0)
    permissive = _permissive(shield)
    plain = shielded = same = 0.0
    for repeat in range(2 * REPEATS):  # alternate, so all three see the same machine
        plain = max(plain, _training_rate(env, None, episodes, repeat))
        shielded = max(shielded, _training_rate(env, shield, episodes, repeat))
        same = max(same, _training_rate(env, permissive, episodes, repeat))
    return [
        {
            "benchmark": "runtime",
            "figure": "Q-learning steps/s, unshielded",
            "value": round(plain),
            "unit": "steps/s",
            "target": "",
        },
        {
            "benchmark": "runtime",
            "figure": "Q-learning steps/s, shielded (L3: preferences and explanations on)",
            "value": round(shielded),
            "unit": "steps/s",
            "target": "",
        },
        {
            "benchmark": "runtime",
            "figure": "shielded / unshielded Q-learning steps/s",
            "value": round(shielded / plain, 3),
            "unit": "ratio",
            "target": ">= 0.85",
        },
        {
            "benchmark": "runtime",
            "figure": "same, shield deciding but never overriding (identical learning)",
            "value": round(same / plain, 3),
            "unit": "ratio",
            "target": "",
        },
    ]


def bench_why(pairs: int = 20_000) -> list[dict[str, Any]]:
    """`shield.why` on a 100 x 100 map (5 % obstacles, the paper's rules plus `never go left
    in free`, so some moves lead into dead ends and carry a witness): random pairs after the
    first call, with and without Q-values, best of 5 in CPU time. Target: 50 us a call."""
    from benchmarks.bench_compile import PAPER_PREFS, PAPER_RULES, grid_spec, random_map
    from shieldlang import compile as compile_shield
    from shieldlang.lang.loading import loads

    spec = loads(grid_spec(random_map(100), [*PAPER_RULES, "never go left in free"], PAPER_PREFS), "why.shield")
    shield = compile_shield(spec)
    shield.why(0, 0)
    rng = np.random.default_rng(0)
    drawn = list(zip(rng.integers(0, shield.n_states, pairs).tolist(), rng.integers(0, shield.n_actions, pairs).tolist()))
    rows = []
    for figure, q in (("why, random pairs", None), ("why, random pairs, with Q-values", np.zeros(shield.n_actions))):
        best = float("inf")
        for _ in range(5):
            start = time.process_time()
            for state, action in drawn:
                shield.why(state, action, q)
            best = min(best, (time.process_time() - start) / pairs)
        rows.append({"benchmark": "runtime, 100x100 map", "figure": figure, "value": round(best * 1e6, 3), "unit": "us", "target": "<= 50"})
    return rows


def _product_shield() -> tuple[Any, Any]:
    """A shield with history and its product world: specs/household_over_time.shield (three
    rules over time, a `once` reward and an `until visiting` preference)."""
    from shieldlang.synthesis.compiler import compile_tables

    result = compile_tables(shieldlang.load(Path(__file__).resolve().parent.parent / "specs" / "household_over_time.shield"))
    return shieldlang.Shield(result.tables, seed=0), result.world


def bench_run_step(number: int = 200_000) -> list[dict[str, Any]]:
    """`run.step` + `run.decide` per step on the longest path: a product state whose safe
    preferred action loses the Q-value comparison to a safe proposal, and a move that leads
    back to the same product state (a bump), so the loop repeats one full step."""
    shield, lifted = _product_shield()
    safe = np.asarray(shield.safe)
    preferred = np.asarray(shield.preferred)
    product = shield.product
    state, proposed, action = next(
        (p, a, b)
        for p in range(shield.n_states)
        for a in range(shield.n_actions)
        for b in range(shield.n_actions)
        if preferred[p] >= 0 and a != preferred[p] and safe[p, a] and safe[p, preferred[p]] and int(lifted.next_state[p, b, 0]) == p
    )
    world = int(product.world_state[state])
    run = shield.start(world)
    if run.state != state:  # a product state that is no run's start: reach it by the move itself
        run.step(action, world)
    assert run.state == state
    q = np.zeros(shield.n_actions)
    q[proposed] = 1.0
    assert run.decide(proposed, q).kind == "kept" and run.step(action, world) == state
    step, decide = run.step, run.decide

    def one() -> None:
        step(action, world)
        decide(proposed, q)

    timer = timeit.Timer(one, timer=time.process_time)
    best = min(timer.repeat(number=number, repeat=REPEATS)) / number
    timer = timeit.Timer(lambda: step(action, world), timer=time.process_time)
    alone = min(timer.repeat(number=number, repeat=REPEATS)) / number
    return [
        {
            "benchmark": "runtime, product",
            "figure": "run.step + run.decide (kept, Q compared), per step",
            "value": round(best * 1e6, 3),
            "unit": "us",
            "target": "<= 2",
        },
        {"benchmark": "runtime, product", "figure": "run.step alone, per step", "value": round(alone * 1e6, 3), "unit": "us", "target": ""},
    ]


def run() -> list[dict[str, Any]]:
    spec = _spec()
    shield = shieldlang.compile(spec, seed=0)
    return [*bench_decide(shield), *bench_run_step(), *bench_batch(shield), *bench_training(spec), *bench_why()]


if __name__ == "__main__":
    for row in run():
        print(f"{row['figure']:<70} {row['value']:>12} {row['unit']:<14} target {row['target'] or '-'}")
