"""MiniGrid worlds: what a shield of a MiniGrid layout costs.

- the whole `shieldlang compile` command on MiniGrid-LavaCrossingS11N5-v0, one seed (target:
  at most 1 s; the process imports gymnasium and minigrid, which is most of it);
- the shield of a fresh layout in process, as `ShieldWrapper(env, spec)` builds it on reset:
  read the layout, enumerate its states, compile (target: at most 50 ms), over 20 seeds;
- the world model alone of bigger layouts (DoorKey-8x8 and -16x16: keys and doors multiply the
  states), and a step of `ShieldWrapper` over a live env with image observations.

`run()` returns rows `{benchmark, figure, value, unit, target}` (benchmarks/run.py prints and
records them). Times are the best of a few runs; nothing here is asserted by the tests.
"""

from __future__ import annotations

import statistics
import sys
import tempfile
import time
import warnings
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from bench_compile import measure_command  # noqa: E402

REPEATS = 3
CROSSING = "MiniGrid-LavaCrossingS11N5-v0"
SPEC = f"""shield "lava crossing"
world minigrid "{CROSSING}" {{
  option seed 0
  label near = facing "lava"
}}
safety {{
  never enter lava
}}
preferences {{
  prefer going towards goal
}}
"""


def _row(benchmark: str, figure: str, value: float, unit: str, target: str) -> dict[str, Any]:
    return {"benchmark": benchmark, "figure": figure, "value": value, "unit": unit, "target": target}


def bench_command(folder: Path) -> list[dict[str, Any]]:
    spec = folder / "crossing.shield"
    spec.write_text(SPEC)
    command = [sys.executable, "-m", "shieldlang", "compile", str(spec), "-o", str(folder / "crossing.npz"), "-q"]
    runs = [measure_command(command) for _ in range(REPEATS)]
    seconds = min(r["seconds"] for r in runs)
    peak = max(r["peak_kb"] for r in runs) / 1024.0
    label = f"shieldlang compile, {CROSSING} seed 0"
    return [_row(label, "wall time (best of 3)", seconds, "s", "<= 1 s"), _row(label, "peak RSS", peak, "MB", "")]


def bench_per_reset() -> list[dict[str, Any]]:
    import gymnasium

    from shieldlang.lang.loading import loads
    from shieldlang.synthesis.compiler import compile_tables
    from shieldlang.worlds.minigrid import layout_world, read_layout

    spec = loads(SPEC, "crossing.shield")
    env = gymnasium.make(CROSSING, disable_env_checker=True)
    layout_ms: list[float] = []
    compile_ms: list[float] = []
    states: list[int] = []
    for seed in range(1, 21):
        env.reset(seed=seed)
        best_layout = best_compile = float("inf")
        for _ in range(REPEATS):
            started = time.perf_counter()
            world = layout_world(spec, read_layout(env))
            built = time.perf_counter()
            compile_tables(spec, world=world)
            done = time.perf_counter()
            best_layout = min(best_layout, built - started)
            best_compile = min(best_compile, done - built)
        layout_ms.append(1000 * best_layout)
        compile_ms.append(1000 * best_compile)
        states.append(world.n_states)
    total = [a + b for a, b in zip(layout_ms, compile_ms)]
    label = f"per-reset shield of a fresh layout, {CROSSING} (20 seeds)"
    return [
        _row(label, "layout -> world model (median)", statistics.median(layout_ms), "ms", ""),
        _row(label, "compile_tables (median)", statistics.median(compile_ms), "ms", ""),
        _row(label, "whole shield (median)", statistics.median(total), "ms", "<= 50 ms"),
        _row(label, "whole shield (worst seed)", max(total), "ms", "<= 50 ms"),
        _row(label, "states (median)", statistics.median(states), "states", ""),
    ]


def bench_bigger() -> list[dict[str, Any]]:
    import gymnasium

    from shieldlang.worlds.minigrid import build_world, reset_layout

    rows = []
    for env_id in ("MiniGrid-DoorKey-8x8-v0", "MiniGrid-DoorKey-16x16-v0", "MiniGrid-FourRooms-v0"):
        env = gymnasium.make(env_id, disable_env_checker=True)
        layout = reset_layout(env, 0)
        seconds = float("inf")
        for _ in range(REPEATS):
            started = time.perf_counter()
            world = build_world(layout)
            seconds = min(seconds, time.perf_counter() - started)
        label = f"world model of {env_id} seed 0"
        rows.append(_row(label, "states", world.n_states, "states", ""))
        rows.append(_row(label, "configurations (hand, doors, objects)", len(world.enumeration.configs), "", ""))  # type: ignore[union-attr]
        rows.append(_row(label, "enumeration time", 1000 * seconds, "ms", ""))
    return rows


def bench_wrapper_step() -> list[dict[str, Any]]:
    import gymnasium
    import numpy as np
    from minigrid.wrappers import ImgObsWrapper

    from shieldlang.envs.wrapper import ShieldWrapper
    from shieldlang.lang.loading import loads

    spec = loads(SPEC, "crossing.shield")
    plain = ImgObsWrapper(gymnasium.make(CROSSING, disable_env_checker=True))
    shielded = ShieldWrapper(ImgObsWrapper(gymnasium.make(CROSSING, disable_env_checker=True)), spec, seed=0)
    rng = np.random.default_rng(0)
    actions = rng.integers(0, 3, size=2000).tolist()

    def steps(env: Any) -> float:
        env.reset(seed=0)
        started = time.perf_counter()
        for action in actions:
            _, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                env.reset(seed=0)
        return (time.perf_counter() - started) / len(actions)

    base = min(steps(plain) for _ in range(REPEATS))
    with_shield = min(steps(shielded) for _ in range(REPEATS))
    label = f"a step of {CROSSING} with image observations"
    return [
        _row(label, "MiniGrid's own step", 1e6 * base, "us", ""),
        _row(label, "ShieldWrapper(env, spec) step", 1e6 * with_shield, "us", ""),
        _row(label, "the shield's share (read state, decide)", 1e6 * (with_shield - base), "us", ""),
    ]


def run() -> list[dict[str, Any]]:
    warnings.filterwarnings("ignore")
    with tempfile.TemporaryDirectory(prefix="shieldlang-bench-") as tmp:
        return [*bench_command(Path(tmp)), *bench_per_reset(), *bench_bigger(), *bench_wrapper_step()]


if __name__ == "__main__":
    for row in run():
        print(row)
