"""World models: every kind of world as the same arrays.

A `WorldModel` (`model`) is states, actions, successors with probabilities, labels and
terminals; `grid` builds one from a map, `gym` from a toy-text environment's `P`; `graph`
holds the searches every later pass runs over a model.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from shieldlang._lazy import lazy_exports

if TYPE_CHECKING:
    from shieldlang.worlds.grid import grid_world_model
    from shieldlang.worlds.gym import gym_world_model
    from shieldlang.worlds.model import WorldModel, describe_state

__all__ = [
    "WorldModel",
    "describe_state",
    "grid_world_model",
    "gym_world_model",
]

__getattr__ = lazy_exports(
    __name__,
    {
        "WorldModel": "model",
        "describe_state": "model",
        "grid_world_model": "grid",
        "gym_world_model": "gym",
    },
)
