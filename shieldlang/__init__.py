"""shieldlang: safety shields and human preferences for tabular reinforcement learning.

    import shieldlang
    spec = shieldlang.load("specs/paper_clockwise.shield")
    shield = shieldlang.compile(spec)
    d = shield.decide(state, proposed, q_values)

Names are imported lazily, so `import shieldlang` (and every `shieldlang` command) stays cheap:
lark is loaded on the first `load`, gymnasium on the first `make_env` or `ShieldWrapper`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from shieldlang._lazy import lazy_exports
from shieldlang.errors import DataError, ShieldlangError, SpecError

if TYPE_CHECKING:
    from shieldlang.envs.grid_env import make_env
    from shieldlang.envs.wrapper import ShieldWrapper
    from shieldlang.lang.loading import load, loads, parse_preference
    from shieldlang.lang.spec import Spec
    from shieldlang.runtime.build import compile
    from shieldlang.runtime.shield import Decision, Shield

__all__ = [
    "DataError",
    "Decision",
    "Shield",
    "ShieldWrapper",
    "ShieldlangError",
    "Spec",
    "SpecError",
    "compile",
    "load",
    "loads",
    "make_env",
    "parse_preference",
]

__getattr__ = lazy_exports(
    "shieldlang",
    {
        "load": "lang.loading",
        "loads": "lang.loading",
        "parse_preference": "lang.loading",
        "Spec": "lang.spec",
        "compile": "runtime.build",
        "Shield": "runtime.shield",
        "Decision": "runtime.shield",
        "make_env": "envs.grid_env",
        "ShieldWrapper": "envs.wrapper",
    },
)
