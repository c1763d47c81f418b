"""`ShieldWrapper`: any gymnasium environment with Discrete states and actions, shielded.

Example, on the built-in scenario of the paper (start in the south-west corner, state 24):

>>> from importlib.resources import files
>>> import shieldlang
>>> spec = shieldlang.loads(files("shieldlang").joinpath("scenarios/paper.shield").read_text())
>>> env = shieldlang.ShieldWrapper(shieldlang.make_env(spec), shieldlang.compile(spec), seed=0)
>>> state, info = env.reset(seed=0)
>>> state
24
>>> env.action_masks()          # up, right, down, left: down and left would leave the grid
array([1, 1, 0, 0], dtype=int8)
>>> state, reward, terminated, truncated, info = env.step(3)   # the agent proposes "left"
>>> decision = info["shield"]
>>> decision.kind, decision.proposed, decision.action
('unsafe', 3, 1)
>>> print(decision.explanation)
I went right instead of left, because going left would leave the grid.
>>> info["violation"]
False
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, SupportsFloat

import gymnasium
import numpy as np
from gymnasium import spaces

from shieldlang.errors import DataError
from shieldlang.lang.spec import Spec
from shieldlang.runtime.policy import ExplanationPolicy
from shieldlang.runtime.run import Run
from shieldlang.runtime.shield import Decision, Shield

QValues = Callable[[int], Any]


class ShieldWrapper(gymnasium.Wrapper[Any, Any, Any, Any]):
    """Replace the unsafe actions of any agent before they reach `env`.

    env       a gymnasium env with `Discrete` observations and actions (start 0), of the same
              sizes as the shield's tables
    shield    a `Shield`; the wrapper works on its own copy (same tables), so its random safe
              replacements are its own and `reset(seed=N)` makes them reproducible
    q_values  optional `q_values(state) -> array [A]` (e.g. an agent's `q_values` method): with
              it the full algorithm runs, preferred actions included; without it only the
              safety part runs, since there are no Q-values to compare a preferred action with
    seed      seed of the wrapper's replacement generator (default: the shield's own seed)
    explain   an explanation policy (`"every"`, `"episode"`, `"first"`, `"surprise"`, `"off"`, or
              an `ExplanationPolicy`): then `info["explanation"]` is the explanation to show
              this step, or None (docs/runtime.md, "When to explain")

    Every step's `info["shield"]` is the `Decision`. `action_masks()` is the int8 mask of the
    current state's safe actions, for maskable agents; where a state has no safe action at all
    it is all ones (the shield then executes the proposal anyway, and an all-zero mask would
    make `Discrete.sample(mask=...)` silently return the first action).

    A shield with history (its tables over product states) over an env that observes world
    states (any env but `make_env`'s `ProductEnv`): the wrapper runs the monitor itself
    (`shield.start`, `run.step`), so the observations stay the world's, decisions and
    `action_masks()` are those of the current product state, `q_values` is called with the
    observation, and `info["product_state"]` and `info["monitor_state"]` say where the run is;
    a step into a monitor state that breaks a rule over time sets `info["violation"]`.
    Over an env that observes product states, the observation is the product state.
    """

    def __init__(
        self,
        env: gymnasium.Env[Any, Any],
        shield: Shield | Spec,
        q_values: QValues | None = None,
        seed: int | None = None,
        explain: str | ExplanationPolicy | None = None,
    ) -> None:
        super().__init__(env)
        #: a live MiniGrid env whose state the wrapper reads itself (envs/minigrid_env.py); with
        #: a `world minigrid` Spec, the shield of each new layout is compiled on reset
        self.minigrid = _minigrid_tracker(env, shield)
        if isinstance(shield, Spec):
            from shieldlang.runtime.build import compile as compile_spec

            shield = compile_spec(shield)  # the spec's own layout, until the first reset
        if not isinstance(shield, Shield):
            raise DataError(f"ShieldWrapper needs a shieldlang Shield, got {type(shield).__name__}")
        #: the wrapper follows the monitor (a shield with history over an env of world states)
        self.tracks_monitor = shield.product is not None and not _observes_product(env)
        n_observed = shield.n_world_states if self.tracks_monitor else shield.n_states
        if self.minigrid is None:
            _check_space(env.observation_space, "observation", n_observed, "world states" if self.tracks_monitor else "states")
        _check_space(env.action_space, "action", shield.n_actions, "actions")
        if self.minigrid is None:
            _check_world(env, shield)
        if q_values is not None and not callable(q_values):
            raise DataError(
                f"q_values must be a callable q_values(state) -> array, got {type(q_values).__name__}",
                hint="pass agent.q_values, not agent.q_values(state)",
            )
        self.shield = shield.with_options() if seed is None else shield.with_options(seed=seed)
        self._source, self._seed = shield, seed
        self.q_values = q_values
        self.last_decision: Decision | None = None
        self._state: int | None = None
        self._run: Run | None = None
        product = shield.product
        self._violated: list[int] = [] if product is None else product.violated.tolist()
        self.explain = explain if isinstance(explain, ExplanationPolicy) or explain is None else ExplanationPolicy(explain)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        observation, info = self.env.reset(seed=seed, options=options)
        if self.minigrid is not None:
            self._use(self.minigrid.reset(self.env))
        if seed is not None:
            self.shield.reseed(seed)
        self._state = self._observed(observation, "reset()")
        if self.tracks_monitor:
            self._run = self.shield.start(self._state)
            self._state = self._run.state
            info = self._where(dict(info))
        self.last_decision = None
        if self.explain is not None:
            self.explain.new_episode()
        return observation, info

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        state = self._state
        if state is None:
            raise gymnasium.error.ResetNeeded("call reset() before step() on a ShieldWrapper")
        proposed = _action(action, self.shield.n_actions)
        run = self._run
        if self.q_values is None:
            q = None
        else:
            q = self.q_values(state if run is None else run.world_state)
        decision = self.shield.decide(state, proposed, q)
        observation, reward, terminated, truncated, info = self.env.step(decision.action)
        info = dict(info)
        info["shield"] = decision
        if self.explain is not None:
            info["explanation"] = decision.explanation if self.explain.admit(decision) else None
        self.last_decision = decision
        self._state = self._observed(observation, "step()")
        if run is not None:
            before = run.monitor_state
            self._state = run.step(decision.action, self._state)
            info = self._where(info)
            # the world env judges only the rules without history; the monitor judges the rest
            violated = self._violated
            rule = violated[run.monitor_state]
            if rule >= 0 and rule != violated[before] and not info.get("violation"):
                info["violation"], info["violation_rule"] = True, rule
        return observation, reward, terminated, truncated, info

    def _where(self, info: dict[str, Any]) -> dict[str, Any]:
        run = self._run
        assert run is not None
        info["product_state"] = run.state
        info["monitor_state"] = run.monitor_state
        info["monitor"] = run.monitor_name
        return info

    def _use(self, shield: Shield) -> None:
        """Switch to the shield of the MiniGrid layout the env was just reset to."""
        if shield is self._source:
            return
        self._source = shield
        self.shield = shield.with_options() if self._seed is None else shield.with_options(seed=self._seed)
        self.tracks_monitor = shield.product is not None
        self._violated = [] if shield.product is None else shield.product.violated.tolist()

    def _observed(self, observation: Any, call: str) -> int:
        """The observation as a state of the shield, or a DataError naming what the env returned
        (a wrapped env that returns 3.7 or None must not be read as state 3 or crash in `int`).
        A live MiniGrid env's state is read from the env itself."""
        if self.minigrid is not None:
            return self.minigrid.state(self.env)
        value = observation
        if isinstance(value, np.ndarray) and value.shape == () and value.dtype.kind in "iu":
            value = value.item()  # a 0-d integer array is an integer
        n = self.shield.n_world_states if self.tracks_monitor else self.shield.n_states
        if isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_)) and 0 <= value < n:
            return int(value)
        raise DataError(
            f"the env's {call} returned the observation {_shown(observation)}, which is not a state of this shield (an integer 0..{n - 1})",
            hint="ShieldWrapper reads Discrete observations: wrap the env that returns the state index itself",
        )

    @property
    def state(self) -> int | None:
        """The current state of the shield's tables as the wrapper tracks it (the product state
        for a shield with history; None before the first reset)."""
        return self._state

    @property
    def run(self) -> Run | None:
        """The run the wrapper follows when it tracks the monitor itself, else None."""
        return self._run

    def action_masks(self) -> np.ndarray:
        """int8 [A]: 1 for the safe actions of the current state (all ones where none is)."""
        if self._state is None:
            raise gymnasium.error.ResetNeeded("call reset() before action_masks()")
        return self.shield.action_mask(self._state)


def _observes_product(env: Any) -> bool:
    """Whether `env` (or a wrapper inside it) observes product states (`ProductEnv`)."""
    while env is not None:
        if getattr(type(env), "observes_product", False):
            return True
        env = getattr(env, "env", None)
    return False


def _minigrid_tracker(env: Any, shield: Any) -> Any:
    """The tracker of a live MiniGrid env (any observation wrapper on top), or None for an env
    that observes the shield's states itself (`make_env`'s) and for every other world."""
    if isinstance(shield, Spec):
        from shieldlang.envs.minigrid_env import MinigridTracker

        return MinigridTracker(env, spec=shield)
    if not isinstance(shield, Shield) or _field(shield.meta.get("world"), "kind") != "minigrid":
        return None
    from shieldlang.envs.minigrid_env import MinigridTracker, observation_is_state

    if observation_is_state(env, shield):
        return None
    return MinigridTracker(env, shield=shield)


def _check_space(space: Any, what: str, expected: int, unit: str) -> None:
    if not isinstance(space, spaces.Discrete):
        raise DataError(
            f"ShieldWrapper needs a Discrete {what} space, got {space!r}",
            hint="shields are tables over integer states and actions; wrap a toy-text or grid world",
        )
    if int(space.start) != 0:
        raise DataError(f"ShieldWrapper needs the {what} space to start at 0, got {space!r}")
    if int(space.n) != expected:
        raise DataError(
            f"the env's {what} space has {int(space.n)} {unit} but the shield has {expected}",
            hint="compile the shield from the spec of this very world",
        )


def _shown(value: Any) -> str:
    text = repr(value)
    return (text if len(text) <= 60 else text[:57] + "...") + f" ({type(value).__name__})"


def _action(action: Any, n_actions: int) -> int:
    """The proposed action as an int: an int, a numpy integer or a 0-d integer array;
    bools, floats (1.5 is not action 1), None and NaN are refused, naming what came."""
    value = action
    if isinstance(value, np.ndarray) and value.shape == () and value.dtype.kind in "iu":
        value = value.item()
    if isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_)):
        if 0 <= value < n_actions:
            return int(value)
        raise DataError(f"action {int(value)} is out of range: the action space is Discrete({n_actions}) (0..{n_actions - 1})")
    raise DataError(
        f"step() needs an integer action of Discrete({n_actions}), got {_shown(action)}",
        hint="pass the action index, e.g. int(np.argmax(q_values))",
    )


def _check_world(env: gymnasium.Env[Any, Any], shield: Shield) -> None:
    """Refuse a shield compiled for another world of the same sizes: a slippery FrozenLake
    shield on a non-slippery lake, a grid shield on a different map.

    Gym worlds: the env's transition table (`env.unwrapped.P`) must be the one of the
    artifact's id and options. Grid worlds (shieldlang's own env): the terminal states must
    agree, and no move the shield allows may be one the env counts as a violation.
    """
    world = shield.meta.get("world")
    kind = _field(world, "kind")
    unwrapped = env.unwrapped
    described = _describe_world(world)
    terminal = getattr(getattr(unwrapped, "world", None), "terminal", None)
    violations = getattr(unwrapped, "violations", None)
    product = shield.product
    if product is not None:
        # the env's arrays are over world states: read them at each product state's world state
        # (a product marks more states terminal than its world: only the world's are compared)
        world_of = np.asarray(product.world_state)
        if terminal is not None and np.shape(terminal) == (product.n_world_states,):
            lifted = np.asarray(terminal, dtype=bool)[world_of]
            if (lifted & ~shield.terminal).any():
                first = int(np.flatnonzero(lifted & ~shield.terminal)[0])
                raise DataError(
                    f"the shield was compiled for {described}, whose terminal states differ from this env's "
                    f"(first at world state {int(world_of[first])})",
                    hint="compile the shield from the spec of this very world",
                )
        terminal = None
        if violations is not None and np.shape(violations) == (product.n_world_states, shield.n_actions):
            violations = np.asarray(violations, dtype=bool)[world_of]
    if terminal is not None and np.shape(terminal) == shield.terminal.shape and not np.array_equal(terminal, shield.terminal):
        different = np.flatnonzero(np.asarray(terminal, dtype=bool) != shield.terminal)
        raise DataError(
            f"the shield was compiled for {described}, whose terminal states differ from this env's (first at state {int(different[0])})",
            hint="compile the shield from the spec of this very world",
        )
    if violations is not None and np.shape(violations) == shield.safe.shape:
        allowed = np.argwhere(shield.safe & np.asarray(violations, dtype=bool))
        if allowed.size:
            state, action = (int(v) for v in allowed[0])
            raise DataError(
                f"the shield allows {len(allowed)} move(s) this env counts as violations, e.g. "
                f"{shield.action_names[action]} from state {state}: it was compiled for another world ({described})",
                hint="compile the shield from the spec of this very world",
            )
    if kind == "gym":
        _check_gym_transitions(unwrapped, shield, str(_field(world, "id")), _field(world, "options") or {}, described)


def _check_gym_transitions(unwrapped: Any, shield: Shield, env_id: str, options: Any, described: str) -> None:
    """Compare the env's `P` with the table of the artifact's id and options (registered ids
    only: building a `module:Name` id would import code, which needs the user's permission)."""
    if getattr(unwrapped, "P", None) is None or ":" in env_id:
        return
    from shieldlang.worlds.gym import GymWorldError, gym_table, table_from_env

    try:
        expected = gym_table(env_id, dict(options))
        actual = table_from_env(env_id, unwrapped)
    except GymWorldError:
        return  # not a world the artifact can name here; the sizes were checked
    same = (
        expected.next_state.shape == actual.next_state.shape
        and np.array_equal(expected.next_state, actual.next_state)
        and np.allclose(expected.probability, actual.probability)
    )
    if not same:
        shown = ", ".join(f"{k}={v!r}" for k, v in dict(options).items())
        raise DataError(
            f"the shield was compiled for {described}"
            + (f" with {shown}" if shown else " with its default options")
            + ", but this env moves differently (its transition table is not that world's)",
            hint="build the env with the options of the spec (e.g. is_slippery), or compile the shield for this env",
        )


def _field(world: Any, name: str) -> Any:
    """A field of the meta's world description, typed (`WorldMeta`) or a plain dict."""
    if isinstance(world, dict):
        return world.get(name)
    return getattr(world, name, None)


def _describe_world(world: Any) -> str:
    kind = _field(world, "kind")
    if kind == "grid":
        return f"a {_field(world, 'rows')} x {_field(world, 'cols')} grid"
    if kind == "gym":
        return f"gym `{_field(world, 'id')}`"
    return "another world"
