"""Export benchmarks: a 1000 x 1000 map (5 % obstacles, `never enter obstacle`, `never leave
grid`) written for Storm and PRISM, after it has been compiled.

`run()` returns rows `{benchmark, figure, value, unit, target}` for benchmarks/run.py. Times are
the best of a few runs, as wall time and as CPU time (on a shared machine the wall time
mostly measures the other loads); nothing here is asserted by the test suite.
"""

from __future__ import annotations

import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

REPEATS = 3
SIDE = 1000


def _map_spec(side: int, density: float = 0.05, seed: int = 0) -> str:
    rng = np.random.default_rng(seed)
    grid = np.where(rng.random((side, side)) < density, ord("#"), ord(".")).astype(np.uint8)
    grid[side - 1, 0], grid[0, side - 1] = ord("S"), ord("G")
    rows = "\n".join("    " + row.tobytes().decode("ascii") for row in grid)
    return f'shield "export-bench"\n\nworld grid {{\n  map """\n{rows}\n  """\n}}\n\nsafety {{\n  never enter obstacle\n  never leave grid\n}}\n'


def _best(function: Callable[[], Any]) -> float:
    times = []
    for _ in range(REPEATS):
        started = time.perf_counter()
        function()
        times.append(time.perf_counter() - started)
    return min(times)


def _cpu(function: Callable[[], Any]) -> float:
    """Best process time: on a shared machine the wall time mostly measures the other loads."""
    times = []
    for _ in range(REPEATS):
        started = time.process_time()
        function()
        times.append(time.process_time() - started)
    return min(times)


def run() -> list[dict[str, Any]]:
    from shieldlang.interop.export import drn_bytes, export_model, prism_bytes, write_files
    from shieldlang.lang.loading import loads
    from shieldlang.synthesis.compiler import compile_tables

    spec = loads(_map_spec(SIDE), "export-bench.shield", max_states=SIDE * SIDE)
    result = compile_tables(spec)

    def model() -> Any:
        return export_model(result.world, spec.safety_rules, spec.lookahead, name=spec.name, qualitative=result.safety)

    exported = model()
    with tempfile.TemporaryDirectory() as tmp:
        drn_path, prism_path = Path(tmp) / "bench.drn", Path(tmp) / "bench.prism"
        drn_total = _best(lambda: write_files(model(), drn=drn_path))
        drn_cpu = _cpu(lambda: write_files(model(), drn=drn_path))
        prism_total = _best(lambda: write_files(model(), prism=prism_path))
        prism_cpu = _cpu(lambda: write_files(model(), prism=prism_path))
        drn_mb = drn_path.stat().st_size / 1e6
        prism_mb = prism_path.stat().st_size / 1e6
    label = f"{SIDE}x{SIDE} map export"
    return [
        {"benchmark": label, "figure": "export model (sinks, labels)", "value": _best(model), "unit": "s", "target": ""},
        {"benchmark": label, "figure": "DRN text", "value": _best(lambda: drn_bytes(exported)), "unit": "s", "target": ""},
        {"benchmark": label, "figure": "--drn: model + text + write", "value": drn_total, "unit": "s", "target": 2.0},
        {"benchmark": label, "figure": "--drn: the same, CPU time", "value": drn_cpu, "unit": "s", "target": 2.0},
        {"benchmark": label, "figure": "DRN size", "value": drn_mb, "unit": "MB", "target": ""},
        {"benchmark": label, "figure": "PRISM text", "value": _best(lambda: prism_bytes(exported)), "unit": "s", "target": ""},
        {"benchmark": label, "figure": "--prism: model + text + write", "value": prism_total, "unit": "s", "target": 2.0},
        {"benchmark": label, "figure": "--prism: the same, CPU time", "value": prism_cpu, "unit": "s", "target": 2.0},
        {"benchmark": label, "figure": "PRISM size", "value": prism_mb, "unit": "MB", "target": ""},
    ]
