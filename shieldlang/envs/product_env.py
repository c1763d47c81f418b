"""The environment of a spec with history: the world's env, observing product states.

A spec with rules over time (or `once` rewards, or `until/after visiting` preferences) is
compiled over the product of its world and the rules' monitors (docs/runtime.md, "Runs:
shields with history"). `make_env(spec)` then returns a `ProductEnv` over the world's own env,
so a tabular agent learns a policy that may depend on the history the rules care about:

    obs                     the product state, `Discrete(S')`: what the shield's tables index
    info["world_state"]     the world's own state (what the world env observed)
    info["monitor_state"]   the monitors' state, and info["monitor"] its description
    info["violation"]       the world env's verdict, or a rule over time broken by this step
                            (on reset: the start position already breaks one)
    info["violation_rule"]  the rule's index in the spec's safety rules (-1 none)

A rule over time is judged by running its monitor (the product map's `update`, and `violated`
per monitor state, or each rule's own flag when the compiler's `Product` is at hand), never by
reading the shield's tables. A rule is violated at the first position where it is false
(docs/language.md, "Rules over time"): a step counts for a rule when its position breaks the
rule and the position before did not, rule by rule. A `once` reward is paid from the product world's
rewards, which pay it the first time only. Everything else (terminated, truncated, the world
env's info) is the world env's.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, SupportsFloat

import gymnasium
import numpy as np
from gymnasium import spaces

from shieldlang.runtime.run import ProductLists
from shieldlang.tables.product_map import ProductMap

if TYPE_CHECKING:
    from shieldlang.lang.spec import Spec
    from shieldlang.worlds.model import WorldModel


class ProductEnv(gymnasium.Wrapper[Any, Any, Any, Any]):
    """`env` (observing world states), observing the product states of `product`.

    `rewards`: the product world (`WorldModel` over product states) whose rewards replace the
    world env's, for `once` rewards; None keeps the world env's rewards. `flags`: bool [M, R],
    monitor states x safety rules, the rules each monitor state's position breaks (default:
    the product map's `violated`, one rule per monitor state).
    """

    #: Environments that observe product states say so: `ShieldWrapper` then reads the
    #: observation instead of tracking the monitor itself.
    observes_product = True

    def __init__(
        self,
        env: gymnasium.Env[Any, Any],
        product: ProductMap,
        rewards: WorldModel | None = None,
        flags: np.ndarray | None = None,
    ) -> None:
        super().__init__(env)
        if not isinstance(env.observation_space, spaces.Discrete) or int(env.observation_space.n) != product.n_world_states:
            raise TypeError(
                f"ProductEnv needs an env observing the product's {product.n_world_states} world states, not {env.observation_space}"
            )
        self.product = product
        self._lists = ProductLists(product)
        violated = np.asarray(product.violated)
        if flags is None:
            rules = max(int(violated.max()) + 1, 0) if violated.size else 0
            flags = np.zeros((violated.shape[0], rules), dtype=bool)
            flags[np.flatnonzero(violated >= 0), violated[violated >= 0]] = True
        flags = np.asarray(flags, dtype=bool)
        # one bit per rule, per monitor state: a step breaks the rules whose bit rises
        self._flags: list[int] = [sum(1 << int(r) for r in np.flatnonzero(row)) for row in flags]
        self.observation_space = spaces.Discrete(product.n_states)
        self._rewards = rewards
        self._state: int | None = None

    @property
    def state(self) -> int | None:
        """The current product state (None before the first reset)."""
        return self._state

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[int, dict[str, Any]]:
        world, info = self.env.reset(seed=seed, options=options)
        state = self._lists.start(int(world))
        self._state = state
        info = self._info(dict(info), int(world), state)
        flags = self._flags[self._lists.monitor[state]]
        if flags:  # a start that already breaks a rule over time (in the kitchen, never charged)
            info["violation"] = True
            info["violation_rule"] = (flags & -flags).bit_length() - 1
        return state, info

    def step(self, action: Any) -> tuple[int, SupportsFloat, bool, bool, dict[str, Any]]:
        if self._state is None:
            raise gymnasium.error.ResetNeeded("call reset() before step()")
        before = self._state
        world, reward, terminated, truncated, info = self.env.step(action)
        lists = self._lists
        w, a = int(world), int(action)
        previous = lists.monitor[before]
        monitor = lists.update[(previous * lists.n_letters + lists.letter[w]) * lists.n_actions + a]
        state = lists.index[w * lists.n_monitors + monitor]
        if state < 0:
            from shieldlang.errors import DataError

            raise DataError(
                f"the world moved to state {w}, which the product does not pair with monitor state {monitor}",
                hint="build the env and the shield from the same spec",
            )
        self._state = state
        info = self._info(dict(info), w, state)
        rising = self._flags[monitor] & ~self._flags[previous]
        if rising:
            if not info.get("violation"):
                info["violation_rule"] = (rising & -rising).bit_length() - 1  # the lowest rule broken
            info["violation"] = True
        if self._rewards is not None:
            reward = self._reward(before, a, state, reward)
        return state, reward, terminated, truncated, info

    def _reward(self, state: int, action: int, following: int, fallback: SupportsFloat) -> SupportsFloat:
        world = self._rewards
        assert world is not None
        slots = np.flatnonzero((world.next_state[state, action] == following) & (world.probability[state, action] > 0))
        if not slots.size:
            return fallback
        return float(world.reward[state, action, int(slots[0])])

    def _info(self, info: dict[str, Any], world: int, state: int) -> dict[str, Any]:
        monitor = self._lists.monitor[state]
        info["world_state"] = world
        info["monitor_state"] = monitor
        info["monitor"] = self._lists.monitor_name(monitor)
        return info


def has_history(spec: Spec) -> bool:
    """Whether `spec` is compiled over a product: rules over time, `once` rewards, or
    preferences scoped `until/after visiting`."""
    if spec.temporal_rules:
        return True
    if getattr(spec.world, "once_rewards", None):
        return True
    return any(getattr(rule, "visit", None) is not None for rule in spec.preference_rules)


def with_history(spec: Spec, env: gymnasium.Env[Any, Any]) -> gymnasium.Env[Any, Any]:
    """`env` itself for a spec without history, else a `ProductEnv` over it (what `make_env` returns)."""
    if not has_history(spec):
        return env
    built = product_of(spec)
    if built is None:
        return env
    product, rewards, flags = built
    once = bool(getattr(spec.world, "once_rewards", None))
    return ProductEnv(env, product, rewards if once else None, flags)


def product_of(spec: Spec) -> tuple[ProductMap, WorldModel, np.ndarray] | None:
    """The spec's product map, product world and per-rule flags [M, R] (the compiler's product
    construction, `shieldlang.synthesis.product.build_product`), or None without history."""
    from shieldlang.synthesis.compiler import world_model
    from shieldlang.synthesis.product import build_product

    built = build_product(spec, world_model(spec))
    if built is None:
        return None
    n_rules = len(spec.safety_rules)
    flags = np.zeros((built.map.n_monitor_states, n_rules), dtype=bool)
    for rule in range(n_rules):
        flags[:, rule] = built.monitor.rule_flag(rule)
    return built.map, built.world, flags
