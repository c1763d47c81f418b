"""Random practice maps, and the one test every learner must pass on them.

    text = random_map(seed)                            # a spec: walls with gaps, 1 or 2 preferences
    outcome = judge(shieldlang.loads(text), "L3", "q-learning", seed=0)
    outcome.ok                                         # final greedy path <= 1.25 x shortest + 2

Maps a user would draw: a rectangle of 7 to 25 cells a side, a few straight walls each with
one or two gaps, start and goal far apart, one or two preference rules picked at random. The
goal is worth the language's default 10, and a crash costs 100: with the default -10,
discounting (gamma 0.95) makes a crash next to the start worth more than a 30-move walk to
the goal, and the unshielded baseline would rightly learn to crash. The
learning benchmark (`benchmarks/bench_learning.py`) and `tests/test_learning.py` share them,
so the figures recorded in `benchmarks/README.md` and the regression test judge the same thing.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np

#: The preference rules a random map draws from.
PREFERENCE_POOL: tuple[str, ...] = (
    "prefer going north",
    "prefer going south",
    "prefer going east",
    "prefer going west",
    "prefer avoiding obstacles clockwise",
    "prefer avoiding obstacles anticlockwise",
    "prefer going towards goal",
)

#: How much longer than a shortest safe path the final greedy episode may be (1.25 x + 2).
SLACK_FACTOR, SLACK_MOVES = 1.25, 2


def random_map(seed: int, rows: int | None = None, cols: int | None = None) -> str:
    """The spec text of random map number `seed` (sizes drawn from 7 to 25 unless given)."""
    rng = np.random.default_rng([20261215, int(seed)])
    rows = int(rows if rows is not None else rng.integers(7, 26))
    cols = int(cols if cols is not None else rng.integers(7, 26))
    while True:
        grid, start, goal = _layout(rng, rows, cols)
        if grid is not None:
            break
    grid[start] = "S"
    grid[goal] = "G"
    lines = "\n".join("    " + " ".join(row) for row in grid.tolist())
    count = 1 + int(rng.integers(2))
    rules = [PREFERENCE_POOL[i] for i in rng.choice(len(PREFERENCE_POOL), size=count, replace=False)]
    preferences = "\n".join(f"  {rule}" for rule in rules)
    return (
        f'shield "random-{seed}"\n\n'
        "world grid {\n"
        f'  map """\n{lines}\n  """\n'
        "  reward step -1\n  reward goal 10\n  reward obstacle -100\n}\n\n"
        "safety {\n  never enter obstacle\n  never leave grid\n}\n\n"
        f"preferences {{\n{preferences}\n}}\n"
    )


def _layout(rng: np.random.Generator, rows: int, cols: int) -> tuple[Any, tuple[int, int], tuple[int, int]]:
    """Walls with gaps, then a start and a goal at least half the map's span apart on a path."""
    grid = np.full((rows, cols), ".", dtype="<U1")
    for _ in range(1 + int(rng.integers(max(1, (rows + cols) // 10)))):
        horizontal = bool(rng.integers(2))
        length = cols if horizontal else rows
        across = rows if horizontal else cols
        line = int(rng.integers(1, across - 1))
        begin = int(rng.integers(0, length // 3))
        end = int(rng.integers(2 * length // 3, length + 1))
        cells = np.arange(begin, end)
        for _gap in range(1 + int(rng.integers(2))):
            at = int(rng.integers(begin, max(begin + 1, end - 1)))
            cells = cells[(cells < at) | (cells > at + int(rng.integers(2)))]
        if horizontal:
            grid[line, cells] = "#"
        else:
            grid[cells, line] = "#"
    free = np.argwhere(grid == ".")
    if free.shape[0] < 2:
        return None, (0, 0), (0, 0)
    start = tuple(int(v) for v in free[rng.integers(free.shape[0])])
    distance = _distances(grid, start)
    far = np.argwhere(distance >= (rows + cols) // 2)
    if far.shape[0] == 0:
        return None, (0, 0), (0, 0)
    goal = tuple(int(v) for v in far[rng.integers(far.shape[0])])
    return grid, (start[0], start[1]), (goal[0], goal[1])


def _distances(grid: np.ndarray, start: tuple[int, ...]) -> np.ndarray:
    """Moves from `start` to every free cell (-1 where walled off): the generator's own
    breadth-first search, independent of the compiler's."""
    rows, cols = grid.shape
    distance = np.full((rows, cols), -1, dtype=np.int64)
    distance[start] = 0
    queue = deque([start])
    while queue:
        r, c = queue.popleft()
        for nr, nc in ((r - 1, c), (r + 1, c), (r, c - 1), (r, c + 1)):
            if 0 <= nr < rows and 0 <= nc < cols and grid[nr, nc] != "#" and distance[nr, nc] < 0:
                distance[nr, nc] = distance[r, c] + 1
                queue.append((nr, nc))
    return distance


def budget(spec: Any) -> int:
    """Training episodes for a map: 60 per 10 free cells, at least 300."""
    free = int((~np.asarray(spec.world.obstacles, dtype=bool)).sum())
    return max(300, (60 * free) // 10)


@dataclass(frozen=True)
class Outcome:
    """One (map, condition, agent, seed): the final greedy episode against a shortest path."""

    condition: str
    agent: str
    learning: str
    episodes: int
    shortest: int | None
    steps: int
    reached: bool
    violations: int
    """violations in training and in the final episode together (0 under every shield)"""

    @property
    def allowed(self) -> int | None:
        """The longest final path that passes: 1.25 x shortest + 2."""
        return None if self.shortest is None else int(SLACK_FACTOR * self.shortest + SLACK_MOVES)

    @property
    def ok(self) -> bool:
        return self.reached and self.allowed is not None and self.steps <= self.allowed


def judge(
    spec: Any,
    condition: str,
    agent_name: str,
    *,
    seed: int = 0,
    learning: str | None = None,
    episodes: int | None = None,
) -> Outcome:
    """Train `agent_name` on `spec` under `condition` (L1..L4, none) with the default settings
    (`learning`: None keeps the agent's default) and play one greedy episode, shielded as it
    trained. For grid specs whose safety rules are those of the corpus (`never enter
    obstacle`, `never leave grid`): the shortest safe path is then a breadth-first walk
    around the obstacles, done here, independently of the compiler."""
    import agents
    from shieldlang.envs.grid_env import make_env
    from shieldlang.runtime.build import compile as compile_spec
    from shieldlang.runtime.conditions import parse_condition

    preset = parse_condition(condition)
    # Four independent streams from one seed, as `shieldlang experiment` draws them (agents
    # may not import the experiment: they use the shield only through its public calls).
    agent_seed, shield_seed, world_seed, eval_seed = np.random.SeedSequence(int(seed)).generate_state(4).tolist()
    shield = eval_shield = None
    if getattr(preset, "shielded", getattr(preset, "shield", True)):
        shield = compile_spec(spec, preferences=preset.preferences, explanations=preset.explanations, seed=shield_seed)
        eval_shield = shield.with_options(explanations=False, seed=eval_seed)
    env = make_env(spec)
    n_states, n_actions = int(env.observation_space.n), int(env.action_space.n)  # type: ignore[attr-defined]
    count = episodes if episodes is not None else budget(spec)
    params: dict[str, Any] = {"epsilon_decay_episodes": max(1, (2 * count) // 3)}
    if learning is not None:
        params["learning"] = learning
    agent = agents.make_agent(agent_name, n_states, n_actions, seed=agent_seed, **params)
    result = agents.train(env, agent, shield, count, seed=world_seed, keep_explanations=False)
    final = agents.evaluate(env, agent, eval_shield, rng=np.random.default_rng(eval_seed), seed=eval_seed)
    layout = spec.world
    goals = np.asarray(layout.goals, dtype=bool).reshape(-1)
    reached = bool(final.terminated and final.final_state is not None and goals[final.final_state])
    grid = np.where(np.asarray(layout.obstacles, dtype=bool), "#", ".")
    distance = _distances(grid, tuple(layout.start))
    found = distance[np.asarray(layout.goals, dtype=bool) & (distance >= 0)]
    return Outcome(
        condition=preset.name,
        agent=agent_name,
        learning=str(getattr(getattr(agent, "params", None), "learning", "paper")),
        episodes=count,
        shortest=int(found.min()) if found.size else None,
        steps=final.steps,
        reached=reached,
        violations=result.violations + final.violations,
    )
