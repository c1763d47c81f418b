"""Synthesis: a checked spec and its world model to the shield's tables.

Safety (`safety`: bad states, forbidden pairs, the winning region), probabilistic rules
(`probabilistic`), preferences (`preferences`), and the compile driver with its warnings
(`compiler`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from shieldlang._lazy import lazy_exports

if TYPE_CHECKING:
    from shieldlang.synthesis.compiler import CompileResult, compile_tables, world_model

__all__ = [
    "CompileResult",
    "compile_tables",
    "world_model",
]

__getattr__ = lazy_exports(
    __name__,
    {
        "CompileResult": "compiler",
        "compile_tables": "compiler",
        "world_model": "compiler",
    },
)
