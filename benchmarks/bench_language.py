"""Language front-end benchmarks (parse + check, in process): a 1000 x 1000 map in v1 form and
with the v2 world items (8 moves, slip, walkers, a chain of region algebra over the whole grid),
a file of 10 000 rules over time and formulas, and a formula nested to the limit.

`run()` returns rows `{benchmark, figure, value, unit, target}`; `benchmarks/run.py language`
prints them (and records them in benchmarks/README.md with --write). Times are the best of 3
(the machine may be shared); nothing here is asserted by the test suite.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from shieldlang.lang.limits import MAX_NESTING
from shieldlang.lang.loading import loads
from shieldlang.lang.parser import parse


def _best(work: Callable[[], object], repeats: int = 3) -> float:
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        work()
        best = min(best, time.perf_counter() - start)
    return best


def big_map(side: int) -> list[str]:
    """A `side` x `side` map, 5 % obstacles, kitchens `K` and chargers `C` here and there."""
    rng = np.random.default_rng(side)
    cells = rng.choice(np.array(list(".#KC")), size=(side, side), p=[0.93, 0.05, 0.01, 0.01])
    cells[1:30, 1:3] = "."  # where the walkers walk
    cells[0, 0], cells[-1, -1] = "S", "G"
    return [" ".join(row) for row in cells]


def grid_text(side: int, extra_world: list[str], safety: list[str]) -> str:
    lines = ["world grid {", '  map """', *("    " + row for row in big_map(side)), '  """']
    lines += ["  legend K = kitchen", "  legend C = charger", *("  " + line for line in extra_world), "}"]
    lines += ["safety {", *("  " + rule for rule in safety), "}"]
    return "\n".join(lines) + "\n"


V2_WORLD = [
    "moves 8 with stay",
    "slip 0.1",
    "region hall rows 400..600 cols 0..999",
    *(f"agent p{i} starts ({10 * i + 1}, 1) walks ({10 * i + 1}, 1), ({10 * i + 1}, 2)" for i in range(3)),
    "region wet = kitchen or charger",
    *(f"region r{i} = {'wet' if i == 0 else f'r{i - 1}'} and not (hall or goal) or kitchen" for i in range(20)),
    "reward charger 5 once",
]
V2_RULES = [
    "never enter obstacle",
    "never enter r19 going north-east",
    "never come within 2 moves of p0",
    "never enter kitchen before visiting charger",
    "always in kitchen implies once in charger or not previously in hall",
]


def _many_rules(count: int) -> str:
    kinds = [
        "never enter kitchen before visiting charger",
        "never enter kitchen going north",
        "always in kitchen implies in charger or not in goal and in kitchen",
        "never come within 3 moves of charger",
    ]
    small = 'world grid {\n  map """\n    S K . C\n    . # . G\n  """\n  legend K = kitchen\n  legend C = charger\n}\n'
    return small + "safety {\n" + "".join(f"  {kinds[i % len(kinds)]}\n" for i in range(count)) + "}\n"


def run() -> list[dict[str, Any]]:
    rows: list[dict[str, Any]] = []

    def row(benchmark: str, figure: str, value: float, unit: str = "s", target: str = "-") -> None:
        rows.append({"benchmark": benchmark, "figure": figure, "value": value, "unit": unit, "target": target})

    v1 = grid_text(1000, [], ["never enter obstacle", "never come within 1 of kitchen"])
    row("1000x1000 map, v1 forms", "parse + check", _best(lambda: loads(v1)), target="~0.12 s (v1 figure)")
    v2 = grid_text(1000, V2_WORLD, V2_RULES)
    row("1000x1000 map, v2 world items and rules", "parse + check", _best(lambda: loads(v2)), target="<= 2x v1")
    many = _many_rules(10_000)
    row("10 000 safety lines (rules over time, formulas)", "parse", _best(lambda: parse(many)))
    row("10 000 safety lines (rules over time, formulas)", "parse + check", _best(lambda: loads(many)))
    deep_text = "world grid 1 by 2 { start (0, 0); goal (0, 1) }\nsafety {\n  always " + "not " * (MAX_NESTING - 1) + "true\n}\n"
    row(f"a formula {MAX_NESTING} levels deep", "parse + check", _best(lambda: loads(deep_text)))
    too_deep = "world grid 1 by 2 { start (0, 0); goal (0, 1) }\nsafety {\n  always " + "not " * 100_000 + "true\n}\n"
    row("a formula 100 000 levels deep", "refused (nested-too-deep)", _best(lambda: _refused(too_deep)), target="no recursion")
    return rows


def _refused(text: str) -> None:
    from shieldlang.errors import SpecError

    try:
        loads(text)
    except SpecError as error:
        assert error.code == "nested-too-deep"
        return
    raise AssertionError("a 100 000-deep formula was accepted")


if __name__ == "__main__":
    for found in run():
        print(found)
