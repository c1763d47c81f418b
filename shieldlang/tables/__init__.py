"""The compiled tables: what a runtime shield needs, and nothing of the spec text.

`CompiledTables` (`compiled`), the `ProductMap` of shields with history (`product_map`), the `.npz` artifact that stores them (`artifact`), and
their pictures for the terminal and PNG (`render`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from shieldlang._lazy import lazy_exports

if TYPE_CHECKING:
    from shieldlang.tables.artifact import load_tables, save_tables
    from shieldlang.tables.compiled import CompiledTables
    from shieldlang.tables.product_map import ProductMap
    from shieldlang.tables.render import render_png, render_text

__all__ = [
    "CompiledTables",
    "ProductMap",
    "load_tables",
    "render_png",
    "render_text",
    "save_tables",
]

__getattr__ = lazy_exports(
    __name__,
    {
        "CompiledTables": "compiled",
        "ProductMap": "product_map",
        "load_tables": "artifact",
        "render_png": "render",
        "render_text": "render",
        "save_tables": "artifact",
    },
)
