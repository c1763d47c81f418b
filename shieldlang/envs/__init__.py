"""Gymnasium environments of a spec's world, and `ShieldWrapper` for any Discrete env.

`make_env` (grid worlds in `grid_env`, toy-text worlds in `gym_env`) reports every
safety violation in `info["violation"]`; `wrapper` shields any environment.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from shieldlang._lazy import lazy_exports

if TYPE_CHECKING:
    from shieldlang.envs.grid_env import GridWorldEnv, make_env
    from shieldlang.envs.wrapper import ShieldWrapper

__all__ = [
    "GridWorldEnv",
    "ShieldWrapper",
    "make_env",
]

__getattr__ = lazy_exports(
    __name__,
    {
        "GridWorldEnv": "grid_env",
        "ShieldWrapper": "wrapper",
        "make_env": "grid_env",
    },
)
