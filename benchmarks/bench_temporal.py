"""Rules over time: what the product with the monitors costs.

- the whole `shieldlang compile` command on the 1000 x 1000 map of bench_compile.py, with and
  without one `before` rule and one `more than 2 times` rule (issue 13's target: at most 3x);
- `compile_tables` time per product transition as the grid grows (linear: flat);
- `always FORMULA` with 6 temporal subformulas on a 100 x 100 grid (target: at most 2 s).

`run()` returns rows `{benchmark, figure, value, unit, target}` (benchmarks/run.py prints and
records them). Times are the best of a few runs; nothing here is asserted by the tests.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from bench_compile import PAPER_PREFS, PAPER_RULES, best, grid_spec, measure_command, random_map  # noqa: E402

REPEATS = 3
TEMPORAL = ["never enter kitchen before visiting charger", "never enter doorway more than 2 times"]
FORMULA = (
    "always (in kitchen implies once in charger) and (historically within 3 not in doorway or previously in hall) "
    "and (not in hall since in charger or once within 5 in kitchen) and (once in hall implies not in kitchen)"
)


def temporal_spec(side: int, safety: list[str], name: str = "temporal") -> str:
    """The map of bench_compile.py with a charger, a kitchen, a doorway and a hall as regions."""
    text = grid_spec(random_map(side, seed=side), PAPER_RULES + safety, PAPER_PREFS, name)
    half, far = side // 2, side - 30
    regions = (
        "  region charger rows 0..4 cols 0..4\n"
        f"  region kitchen rows {half}..{half + side // 50} cols {half}..{half + side // 50}\n"
        f"  region doorway rows 10..12 cols {far}..{far + 10}\n"
        f"  region hall rows {side - 10}..{side - 1} cols 0..{side // 2}\n"
    )
    return text.replace('  """\n}', '  """\n' + regions + "}")


def bench_command(folder: Path) -> list[dict[str, Any]]:
    rows = []
    seconds: dict[str, float] = {}
    for kind, safety in (("without", []), ("with", TEMPORAL)):
        spec = folder / f"map1000_{kind}.shield"
        spec.write_text(temporal_spec(1000, safety, f"map1000-{kind}"))
        command = [
            sys.executable,
            "-m",
            "shieldlang",
            "compile",
            str(spec),
            "-o",
            str(folder / f"{kind}.npz"),
            "-q",
            "--max-states",
            "10000000",
        ]
        runs = [measure_command(command) for _ in range(REPEATS)]
        seconds[kind] = min(r["seconds"] for r in runs)
        peak = max(r["peak_kb"] for r in runs) / 1024.0
        label = "shieldlang compile, 1000x1000 map" + (", `before` + `more than 2 times`" if safety else ", no rule over time")
        rows.append(_row(label, "wall time (best of 3)", seconds[kind], "s", ""))
        rows.append(_row(label, "peak RSS", peak, "MB", ""))
    rows.append(
        _row("1000x1000 map, with the two rules over time", "compile time ratio", seconds["with"] / seconds["without"], "x", "<= 3x")
    )

    from shieldlang.lang.loading import load
    from shieldlang.synthesis.compiler import compile_tables
    from shieldlang.synthesis.product import build_product

    loaded = load(folder / "map1000_with.shield", max_states=10_000_000)
    result = compile_tables(loaded)
    assert result.product is not None
    rows.append(_row("1000x1000 map, with the two rules over time", "product states", result.product.n_states, "states", ""))
    rows.append(_row("1000x1000 map, with the two rules over time", "monitor states", result.product.monitor.n_states, "states", ""))
    world = result.product.base
    rows.append(_row("1000x1000 map, in process", "build_product", best(lambda: build_product(loaded, world)), "s", ""))
    rows.append(_row("1000x1000 map, in process", "compile_tables with the product", best(lambda: compile_tables(loaded), 2), "s", ""))
    return rows


def bench_linear() -> list[dict[str, Any]]:
    from shieldlang.lang.loading import loads
    from shieldlang.synthesis.compiler import compile_tables

    rows = []
    per: dict[int, float] = {}
    for side in (100, 300, 1000):
        checked = loads(temporal_spec(side, TEMPORAL), f"t{side}.shield", max_states=10_000_000)

        def once(checked: Any = checked) -> Any:
            return compile_tables(checked)

        seconds = best(once, 2)
        result = compile_tables(checked)
        transitions = int(result.world.next_state.size)
        per[side] = seconds / transitions * 1e9
        rows.append(_row(f"compile_tables, {side}x{side} map, two rules over time", "time per product transition", per[side], "ns", "flat"))
    rows.append(
        _row(
            "compile_tables, two rules over time, 1000^2 vs 100^2", "ratio of time per transition", per[1000] / per[100], "x", "~1 (linear)"
        )
    )
    return rows


def bench_formula() -> list[dict[str, Any]]:
    from shieldlang.lang.loading import loads
    from shieldlang.synthesis.compiler import compile_tables

    spec = loads(temporal_spec(100, [FORMULA]), "formula.shield")
    seconds = best(lambda: compile_tables(spec))
    result = compile_tables(spec)
    assert result.product is not None
    return [
        _row("`always` with 6 temporal subformulas, 100x100 map", "compile_tables", seconds, "s", "<= 2 s"),
        _row("`always` with 6 temporal subformulas, 100x100 map", "monitor states", result.product.monitor.n_states, "states", ""),
        _row("`always` with 6 temporal subformulas, 100x100 map", "product states", result.product.n_states, "states", ""),
    ]


def run() -> list[dict[str, Any]]:
    with tempfile.TemporaryDirectory() as folder:
        started = time.perf_counter()
        rows = bench_formula() + bench_linear() + bench_command(Path(folder))
        rows.append(_row("bench_temporal", "total", time.perf_counter() - started, "s", ""))
        return rows


def _row(benchmark: str, figure: str, value: float, unit: str, target: str) -> dict[str, Any]:
    return {"benchmark": benchmark, "figure": figure, "value": value, "unit": unit, "target": target}


if __name__ == "__main__":
    for row in run():
        print(row)
