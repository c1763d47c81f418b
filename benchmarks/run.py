"""Run every benchmark (`benchmarks/bench_*.py`, each with `run() -> list[dict]`), print a
table, and record it in benchmarks/README.md between the results markers.

    python benchmarks/run.py            all benchmarks
    python benchmarks/run.py compile    only bench_compile.py (printed; --write replaces its rows,
                                        keeping every other benchmark's)
    python benchmarks/run.py --no-write print, leave the README alone
"""

from __future__ import annotations

import argparse
import datetime
import importlib.util
import os
import platform
import sys
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
README = HERE / "README.md"
BEGIN, END = "<!-- results:begin -->", "<!-- results:end -->"
COLUMNS = ("benchmark", "figure", "value", "unit", "target")


def discover(names: list[str]) -> list[Path]:
    found = sorted(HERE.glob("bench_*.py"))
    if names:
        found = [p for p in found if p.stem.removeprefix("bench_") in names or p.stem in names]
    return found


def load(path: Path) -> Any:
    spec = importlib.util.spec_from_file_location(path.stem, path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def format_value(value: Any) -> str:
    if isinstance(value, float):
        if value == 0 or abs(value) >= 100:
            return f"{value:.0f}"
        if abs(value) >= 1:
            return f"{value:.2f}"
        return f"{value:.3g}"
    return str(value)


def format_target(target: Any, unit: str) -> str:
    """Text targets as given; a number is an upper bound in the row's unit; none is "-"."""
    if target is None or target == "":
        return "-"
    if isinstance(target, (int, float)) and not isinstance(target, bool):
        return f"<= {format_value(float(target))} {unit}"
    return str(target)


def table(rows: list[dict[str, Any]]) -> str:
    cells = [
        [str(r["benchmark"]), str(r["figure"]), format_value(r["value"]), str(r["unit"]), format_target(r.get("target"), str(r["unit"]))]
        for r in rows
    ]
    lines = ["| " + " | ".join(COLUMNS) + " |", "|" + "|".join(" --- " for _ in COLUMNS) + "|"]
    lines.extend("| " + " | ".join(c) + " |" for c in cells)
    return "\n".join(lines)


def machine() -> str:
    return (
        f"{platform.platform()}, {os.cpu_count()} CPUs, Python {platform.python_version()}, "
        f"{datetime.datetime.now().astimezone():%Y-%m-%d %H:%M %Z}"
    )


def record(rows: list[dict[str, Any]], files: list[str]) -> None:
    """Put `rows` into the README's results block. A partial run replaces only the rows of the
    benchmarks it ran (by their `benchmark` column) and keeps the others where they are, with
    a "Machine:" line per run that says which files its rows came from and when."""
    readme = README.read_text() if README.exists() else f"# Benchmarks\n\n{BEGIN}\n{END}\n"
    if BEGIN not in readme or END not in readme:
        readme = readme.rstrip("\n") + f"\n\n{BEGIN}\n{END}\n"
    head, rest = readme.split(BEGIN, 1)
    block, tail = rest.split(END, 1)
    old_runs, old_rows = parse_block(block)
    fresh = table(rows).splitlines()[2:]
    names = {str(r["benchmark"]) for r in rows}
    kept: list[str] = []
    for line in old_rows:
        if _cells(line)[0] in names:
            if fresh:  # the new rows stand where the first replaced one stood
                kept.extend(fresh)
                fresh = []
        else:
            kept.append(line)
    kept.extend(fresh)
    runs = [line for line in old_runs if not set(_files_of(line)) <= set(files)]
    runs.append(f"Machine: {machine()}. Benchmarks: {', '.join(files)}.")
    header = table([]).splitlines()
    text = "\n\n".join(["\n".join(runs), "\n".join(header + kept)])
    README.write_text(f"{head}{BEGIN}\n{text}\n{END}{tail}")


def parse_block(block: str) -> tuple[list[str], list[str]]:
    """The "Machine:" lines and the table's data rows of a results block."""
    lines = [line.strip() for line in block.splitlines()]
    runs = [line for line in lines if line.startswith("Machine:")]
    rows = [line for line in lines if line.startswith("| ") and not line.startswith("| benchmark |") and set(_cells(line)) != {"---"}]
    return runs, rows


def _cells(row: str) -> list[str]:
    return [cell.strip() for cell in row.strip().strip("|").split("|")]


def _files_of(run_line: str) -> list[str]:
    _, _, files = run_line.partition("Benchmarks: ")
    return [name.strip() for name in files.rstrip(".").split(",") if name.strip()]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("names", nargs="*", help="benchmarks to run (default all), e.g. compile")
    parser.add_argument("--no-write", action="store_true", help="do not rewrite benchmarks/README.md")
    parser.add_argument("--write", action="store_true", help="record even a partial run in the README")
    args = parser.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    rows: list[dict[str, Any]] = []
    modules = discover(args.names)
    if not modules:
        print("no benchmarks found", file=sys.stderr)
        return 2
    for path in modules:
        print(f"running {path.name} ...", file=sys.stderr, flush=True)
        rows.extend(load(path).run())
    result = table(rows)
    print(result)
    if args.names and not args.write:
        print("partial run: README.md left alone (pass --write to record it)", file=sys.stderr)
    elif not args.no_write:
        record(rows, [p.name for p in modules])
        print(f"recorded in {README.relative_to(ROOT)}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
