"""Training as the page watches it: exactly what `shieldlang run` runs, as a stream of events.

The same public calls as `shieldlang run` (`compile`, `make_env`, `agents.make_agent`,
`agents.train`, `agents.evaluate`) with the same defaults (epsilon
decaying over two thirds of the episodes, the agent's own learning default); the environment is wrapped in a recorder
that notes each state the robot visits, so the page can play the moves back. A test checks
that the summary equals `shieldlang run --summary-json` for the same spec, condition and seed.

`stream_training` runs the training in a worker thread and yields JSON-able events as they
happen; closing the generator (the browser went away) stops the training at the next episode.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import gymnasium

from shieldlang.errors import DataError, ShieldlangError

#: The most episodes one request may train (a bound on the work one page can ask for).
MAX_EPISODES = 2000
#: Trainings running at once; more wait their turn (the machine has few cores).
CONCURRENT_TRAININGS = 2

_slots = threading.BoundedSemaphore(CONCURRENT_TRAININGS)


@dataclass(frozen=True)
class TrainingRequest:
    """What to train: a checked spec, a condition name, and the learning options of `run`."""

    spec: Any
    condition: str = "L3"
    episodes: int = 100
    seed: int = 0
    agent: str = "q-learning"


def request_from_json(spec: Any, data: dict[str, Any]) -> TrainingRequest:
    """Validated training options from the page; DataError names a bad one."""
    from shieldlang.runtime.conditions import parse_condition

    condition = parse_condition(str(data.get("condition", "L3"))).name
    episodes = data.get("episodes", 100)
    seed = data.get("seed", 0)
    for name, value, low in (("episodes", episodes, 1), ("seed", seed, 0)):
        if isinstance(value, bool) or not isinstance(value, int) or value < low:
            raise DataError(f"`{name}` must be a whole number from {low}, got {value!r}", where="training")
    if episodes > MAX_EPISODES:
        raise DataError(f"{episodes} episodes is too many for the studio", hint=f"at most {MAX_EPISODES}", where="training")
    agent = str(data.get("agent", "q-learning"))
    return TrainingRequest(spec, condition, episodes, seed, agent)


class _Recorder(gymnasium.Wrapper):  # type: ignore[type-arg]
    """Notes the states of the current episode (reset, then one per step), nothing else: the
    world's states, also for a spec with history, whose env observes product states."""

    def __init__(self, env: Any) -> None:
        super().__init__(env)
        self.path: list[int] = []

    def reset(self, **kwargs: Any) -> Any:
        observation, info = self.env.reset(**kwargs)
        self.path = [int(info.get("world_state", observation))]
        return observation, info

    def step(self, action: Any) -> Any:
        result = self.env.step(action)
        self.path.append(int(result[4].get("world_state", result[0])))
        return result


class _Stopped(Exception):
    """Raised inside the training loop when the page has gone away."""


def _episode_event(kind: str, stats: Any, path: list[int], explained: list[tuple[int, Any]]) -> dict[str, Any]:
    """One episode for the page: the states visited and each explanation at its step (the
    decision at step k is the move from `path[k]` to `path[k + 1]`)."""
    return {
        "type": kind,
        "episode": int(stats.episode),
        "reward": float(stats.reward),
        "steps": int(stats.steps),
        "violations": int(stats.violations),
        "overrides": int(stats.overrides["unsafe"] + stats.overrides["preferred"]),
        "reached_goal": bool(stats.terminated),
        "path": path,
        "explanations": [{"step": step, "text": d.explanation, "kind": d.explanation_kind} for step, d in explained],
    }


def run_training(request: TrainingRequest, emit: Any, stop: threading.Event | None = None) -> dict[str, Any]:
    """Train as `shieldlang run` does, calling `emit(event)` for every episode and the final
    greedy one; returns the summary `run --summary-json` writes. `stop` ends it early."""
    import agents
    from shieldlang.envs.grid_env import episode_step_limit, make_env
    from shieldlang.runtime.build import compile as compile_spec
    from shieldlang.runtime.conditions import parse_condition

    spec = request.spec
    condition = parse_condition(request.condition)
    shield = None
    if condition.shielded:
        shield = compile_spec(spec, preferences=condition.preferences, explanations=condition.explanations, seed=request.seed)
    env = make_env(spec)
    recorder = _Recorder(env)
    n_states, n_actions = int(env.observation_space.n), int(env.action_space.n)  # type: ignore[attr-defined]
    # The step limit of `shieldlang run` without --max-steps: the world's own, else 4 per state.
    max_steps = episode_step_limit(env)
    params: dict[str, Any] = {"epsilon_decay_episodes": max(1, (2 * request.episodes) // 3)}
    agent: Any = agents.make_agent(request.agent, n_states, n_actions, seed=request.seed, **params)

    pending: list[tuple[int, Any]] = []  # (step, decision) of the current episode's explanations

    def on_explanation(decision: Any, episode: int, step: int) -> None:
        pending.append((step, decision))

    def on_episode(stats: Any) -> None:
        emit(_episode_event("episode", stats, recorder.path, pending))
        pending.clear()
        if stop is not None and stop.is_set():
            raise _Stopped

    emit(
        {
            "type": "start",
            "condition": condition.name,
            "description": condition.description,
            "episodes": request.episodes,
            "agent": request.agent,
            "seed": request.seed,
            "explanations": condition.explanations,
        }
    )
    result = agents.train(
        recorder,
        agent,
        shield,
        request.episodes,
        seed=request.seed,
        on_episode=on_episode,
        on_explanation=on_explanation if condition.explanations else None,
        max_steps=max_steps,
    )
    final = agents.evaluate(recorder, agent, shield, on_explanation=on_explanation if condition.explanations else None, max_steps=max_steps)
    emit(_episode_event("final", final, recorder.path, pending))
    summary = result.summary()
    learning = str(getattr(getattr(agent, "params", None), "learning", "safe"))
    summary.update({"condition": condition.name, "agent": request.agent, "learning": learning, "seed": request.seed, "spec": spec.name})
    summary["final"] = final.summary()
    return summary


def stream_training(request: TrainingRequest) -> Iterator[dict[str, Any]]:
    """The events of one training as they happen, then `{"type": "done", "summary": ...}` (or
    `{"type": "error", ...}`). Waits for a free slot first (`{"type": "queued"}` meanwhile)."""
    events: queue.Queue[dict[str, Any] | None] = queue.Queue()
    stop = threading.Event()

    def work() -> None:
        try:
            summary = run_training(request, events.put, stop)
            events.put({"type": "done", "summary": summary})
        except _Stopped:
            pass
        except ShieldlangError as error:
            events.put({"type": "error", "message": getattr(error, "message", str(error)), "hint": getattr(error, "hint", None)})
        except Exception as error:  # a bug must reach the page as a message, not a hung stream
            events.put({"type": "error", "message": f"training failed: {type(error).__name__}: {error}", "hint": None})
        finally:
            _slots.release()
            events.put(None)

    if not _slots.acquire(blocking=False):
        yield {"type": "queued"}
        _slots.acquire()
    thread = threading.Thread(target=work, name="studio-training", daemon=True)
    try:
        thread.start()
    except BaseException:
        _slots.release()
        raise
    try:
        while (event := events.get()) is not None:
            yield event
    finally:
        stop.set()
