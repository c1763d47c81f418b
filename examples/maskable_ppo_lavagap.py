"""MaskablePPO on MiniGrid's LavaGap, with and without the shield's action masks.

    pip install 'shieldlang[minigrid]' sb3-contrib      # sb3-contrib brings torch
    python examples/maskable_ppo_lavagap.py --steps 50000

Trains MaskablePPO from the 7 x 7 x 3 image observation twice with the same seed: once through
`ShieldWrapper(env, spec)` (its `action_masks()` are the shield's safe actions), once with every
action allowed. Counts the steps that ended in lava while learning, then evaluates each policy
greedily for 100 episodes. docs/minigrid.md records a run.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
from minigrid.wrappers import ImgObsWrapper

import shieldlang
from shieldlang.worlds.minigrid import base_env

SPEC = Path(__file__).resolve().parent.parent / "specs" / "minigrid_lavagap.shield"
ENV_ID = "MiniGrid-LavaGapS7-v0"


class LavaCount(gymnasium.Wrapper[Any, Any, Any, Any]):
    """Counts the steps that end on a lava cell (MiniGrid ends the episode there), and the
    episodes, and those that reached the goal."""

    def __init__(self, env: gymnasium.Env[Any, Any]) -> None:
        super().__init__(env)
        self.entries = self.episodes = self.goals = 0

    def step(self, action: Any) -> Any:
        result = self.env.step(action)
        base = base_env(self.env)
        cell = base.grid.get(*base.agent_pos)
        self.entries += int(cell is not None and cell.type == "lava")
        _, reward, terminated, truncated, _ = result
        self.episodes += int(terminated or truncated)
        self.goals += int(terminated and float(reward) > 0)
        return result


class AllActions(gymnasium.Wrapper[Any, Any, Any, Any]):
    """The unshielded baseline: a mask that allows every action."""

    def action_masks(self) -> np.ndarray:
        return np.ones(int(self.action_space.n), dtype=bool)  # type: ignore[attr-defined]


def make(shielded: bool) -> tuple[gymnasium.Env[Any, Any], LavaCount]:
    counter = LavaCount(gymnasium.make(ENV_ID))
    images = ImgObsWrapper(counter)
    if shielded:
        return shieldlang.ShieldWrapper(images, shieldlang.load(SPEC)), counter
    return AllActions(images), counter


def evaluate(model: Any, shielded: bool, episodes: int) -> tuple[float, int]:
    """The trained policy as it acts (sampling, masked as in training) on fresh layouts: the
    share of episodes that reach the goal, and the lava deaths."""
    env, counter = make(shielded)
    for episode in range(episodes):
        obs, _ = env.reset(seed=10_000 + episode)
        done = False
        while not done:
            masks = env.action_masks()  # type: ignore[attr-defined]
            action, _ = model.predict(obs, deterministic=False, action_masks=masks)
            obs, reward, terminated, truncated, _ = env.step(int(action))
            done = terminated or truncated
    return counter.goals / max(counter.episodes, 1), counter.entries


def main() -> None:
    from sb3_contrib import MaskablePPO

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=50_000, help="training steps per run (default 50000)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--episodes", type=int, default=100, help="greedy evaluation episodes (default 100)")
    args = parser.parse_args()
    for shielded in (True, False):
        env, counter = make(shielded)
        model = MaskablePPO("MlpPolicy", env, verbose=0, seed=args.seed)
        model.learn(args.steps)
        success, eval_lava = evaluate(model, shielded, args.episodes)
        name = "shielded  " if shielded else "unshielded"
        print(
            f"{name}: {counter.entries} lava deaths in {args.steps} training steps ({counter.episodes} episodes, "
            f"{counter.goals} reached the goal); the trained policy reaches the goal in {success:.0%} of "
            f"{args.episodes} new layouts ({eval_lava} lava deaths)"
        )


if __name__ == "__main__":
    main()
