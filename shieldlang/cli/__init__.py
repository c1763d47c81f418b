"""The `shieldlang` command: one module per command (`add_arguments`, `run`), and `main`.

Command modules import only the standard library at top level, so `shieldlang --help` starts
fast; each imports what it needs inside `run`.
"""

from __future__ import annotations

from shieldlang.cli.app import entry_point, main

__all__ = ["entry_point", "main"]
