"""Writing and loading the artifact (issue 17): `shieldlang/3` against `shieldlang/2`.

The same tables, written by `save_tables` (`shieldlang/3`: compactly encoded) and as
`shieldlang/2` stored them (every array as it is, the meta a 4-byte-a-character string, the
checksum over the arrays, deflated at level 1: `write_plain` below is that writer), then loaded
by `load_tables`, which reads both. Two artifacts: the 1000 x 1000 map of bench_compile.py, and
the same map with bench_temporal.py's two rules over time (6 M product states). Writes and
loads alternate, best of `REPEATS` in CPU time (`time.process_time`), so the ratios hold on a
shared machine. `run()` returns rows `{benchmark, figure, value, unit, target}`.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
import time
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from bench_compile import PAPER_PREFS, PAPER_RULES, grid_spec, random_map  # noqa: E402
from bench_temporal import TEMPORAL, temporal_spec  # noqa: E402

REPEATS = 3


def write_plain(tables: Any, path: Path) -> None:
    """What the `shieldlang/2` writer wrote: the arrays as they are, the meta a 0-d str."""
    from shieldlang.tables.artifact import ARRAYS, PRODUCT_ARRAYS, WITNESS_ARRAYS, tables_checksum
    from shieldlang.tables.compiled import CHECKSUM_KEY

    arrays = {
        name: np.ascontiguousarray(getattr(tables, name), dtype=dtype) for name, (dtype, _) in (*ARRAYS.items(), *WITNESS_ARRAYS.items())
    }
    meta = tables.meta.to_json()
    meta.pop(CHECKSUM_KEY, None)
    meta["format"] = "shieldlang/2"
    if tables.product is not None:
        for name, (dtype, _) in PRODUCT_ARRAYS.items():
            arrays[name] = np.ascontiguousarray(getattr(tables.product, name.removeprefix("product_")), dtype=dtype)
        meta["monitor_names"] = list(tables.product.monitor_names)
    meta[CHECKSUM_KEY] = tables_checksum(arrays, meta)
    with zipfile.ZipFile(path, mode="w", compression=zipfile.ZIP_DEFLATED, compresslevel=1) as archive:
        for name, array in {"meta": np.array(json.dumps(meta, ensure_ascii=False)), **arrays}.items():
            with archive.open(name + ".npy", mode="w", force_zip64=True) as member:
                np.lib.format.write_array(member, array, allow_pickle=False)


def _cpu(function: Callable[[], Any]) -> float:
    started = time.process_time()
    function()
    return time.process_time() - started


def bench(label: str, tables: Any, folder: Path) -> list[dict[str, Any]]:
    from shieldlang.tables.artifact import load_tables, save_tables

    new, old = folder / f"{label}.v3.npz", folder / f"{label}.v2.npz"
    best = {"write 3": 1e9, "write 2": 1e9, "load 3": 1e9, "load 2": 1e9}
    for _ in range(REPEATS):
        best["write 3"] = min(best["write 3"], _cpu(lambda: save_tables(tables, new)))
        best["write 2"] = min(best["write 2"], _cpu(lambda: write_plain(tables, old)))
        best["load 3"] = min(best["load 3"], _cpu(lambda: load_tables(new, max_bytes=1 << 31)))
        best["load 2"] = min(best["load 2"], _cpu(lambda: load_tables(old, max_bytes=1 << 31)))
    name = f"artifact, {label} ({tables.n_states:,} states)"
    return [
        _row(name, "write shieldlang/3 (CPU, best of 3)", best["write 3"], "s", ""),
        _row(name, "write shieldlang/2 (CPU, best of 3)", best["write 2"], "s", ""),
        _row(name, "write: shieldlang/2 over shieldlang/3", best["write 2"] / best["write 3"], "x", ""),
        _row(name, "load shieldlang/3 (CPU, best of 3)", best["load 3"], "s", ""),
        _row(name, "load shieldlang/2 (CPU, best of 3)", best["load 2"], "s", ""),
        _row(name, "load: shieldlang/2 over shieldlang/3", best["load 2"] / best["load 3"], "x", ""),
        _row(name, "file shieldlang/3", os.path.getsize(new) / 1e6, "MB", ""),
        _row(name, "file shieldlang/2", os.path.getsize(old) / 1e6, "MB", ""),
    ]


def _row(benchmark: str, figure: str, value: float, unit: str, target: str) -> dict[str, Any]:
    return {"benchmark": benchmark, "figure": figure, "value": value, "unit": unit, "target": target}


def run() -> list[dict[str, Any]]:
    from shieldlang.lang.loading import loads
    from shieldlang.synthesis.compiler import compile_tables

    rows = [_row("machine load", "load average (1 min) at the start", os.getloadavg()[0], "", "")]
    with tempfile.TemporaryDirectory(prefix="shieldlang-bench-") as tmp:
        folder = Path(tmp)
        text = grid_spec(random_map(1000), PAPER_RULES, PAPER_PREFS, "map1000")
        rows += bench("1000x1000 map", compile_tables(loads(text, "map1000.shield")).tables, folder)
        text = temporal_spec(1000, TEMPORAL, "map1000-with")
        rows += bench(
            "1000x1000 map with two rules over time", compile_tables(loads(text, "t.shield", max_states=10_000_000)).tables, folder
        )
    return rows


if __name__ == "__main__":
    for row in run():
        print(row)
