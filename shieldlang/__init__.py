"""shieldlang: safety shields and human preferences for tabular reinforcement learning.

    import shieldlang
    spec = shieldlang.load("specs/paper_clockwise.shield")
    shield = shieldlang.compile(spec)
    d = shield.decide(state, proposed, q_values)

Names are imported lazily, so `import shieldlang` (and every `shieldlang` command) stays cheap:
lark is loaded on the first `load`, gymnasium on the first `make_env` or `ShieldWrapper`.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from shieldlang.errors import DataError, ShieldlangError, SpecError

if TYPE_CHECKING:
    from shieldlang.compiler import compile
    from shieldlang.frontend import load, loads, parse_preference
    from shieldlang.env import make_env
    from shieldlang.shield import Decision, Shield
    from shieldlang.spec import Spec
    from shieldlang.wrapper import ShieldWrapper

_LAZY = {
    "load": "shieldlang.frontend",
    "loads": "shieldlang.frontend",
    "parse_preference": "shieldlang.frontend",
    "compile": "shieldlang.compiler",
    "Shield": "shieldlang.shield",
    "Decision": "shieldlang.shield",
    "make_env": "shieldlang.env",
    "ShieldWrapper": "shieldlang.wrapper",
    "Spec": "shieldlang.spec",
}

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


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'shieldlang' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value
