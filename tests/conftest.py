"""Shared test set-up: hypothesis profiles and a helper that runs `shieldlang` as a user does."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings

ROOT = Path(__file__).resolve().parent.parent

settings.register_profile("dev", max_examples=60, deadline=None)
settings.register_profile("ci", max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True)
#: `make fuzz`: FUZZ_EXAMPLES inputs per fuzz test (issue 12 asks 100,000 per category for the long run).
settings.register_profile(
    "fuzz", max_examples=int(os.environ.get("FUZZ_EXAMPLES", "5000")), deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci" if os.environ.get("CI") else "dev"))


def shieldlang_command() -> list[str]:
    """The installed console script next to this interpreter, else `python -m shieldlang`."""
    script = Path(sys.executable).parent / "shieldlang"
    if script.exists():
        return [str(script)]
    found = shutil.which("shieldlang")
    return [found] if found else [sys.executable, "-m", "shieldlang"]


def run_shieldlang(*args: str, cwd: Path | str | None = None, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    env.setdefault("MPLBACKEND", "Agg")
    return subprocess.run(
        [*shieldlang_command(), *args],
        cwd=cwd or ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


@pytest.fixture
def shieldlang_cli():  # type: ignore[no-untyped-def]
    """`shieldlang_cli("check", "x.shield")` -> CompletedProcess with text stdout/stderr."""
    return run_shieldlang


def assert_no_traceback(result: subprocess.CompletedProcess[str]) -> None:
    assert "Traceback" not in result.stderr, result.stderr
    assert "Traceback" not in result.stdout, result.stdout
