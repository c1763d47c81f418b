"""Lazy package exports: a package names its public API without importing it.

Every stage package re-exports its main names, but `import shieldlang.lang` must not load
lark, nor `import shieldlang.envs` gymnasium, so `shieldlang --help` stays fast. A package
lists where each name lives and calls `lazy_exports`; the name is imported on first use and
then cached in the package's namespace.
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable, Mapping
from typing import Any


def lazy_exports(package: str, homes: Mapping[str, str]) -> Callable[[str], Any]:
    """A module `__getattr__` that imports `name` from `package.homes[name]` on first use."""

    def __getattr__(name: str) -> Any:
        home = homes.get(name)
        if home is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(f"{package}.{home}"), name)
        setattr(sys.modules[package], name, value)
        return value

    return __getattr__
