"""Tables of a grid with moving agents: each world state is a cell and where the agents are.

The compiler stores `meta["agents"]` (`worlds.agents.agents_meta`): the agents' names and
kinds, how many configurations there are, each agent's cell in each configuration and its
route or reachable cells. World state `q * rows * cols + cell` is the robot in `cell` with the
agents in configuration `q`; this module is the one reader of that layout, so `show`, the
explanations and the environments name and draw joint states the same way without the spec.

Consequence phrases of rules about an agent say where the agent may be after the step with
the placeholder `{at:NAME}` ("come within 1 of the person, who may step to {at:person}"),
filled in here from the violation state (`fill_agents`).
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from shieldlang.errors import DataError

#: The meta key of the agents' layout.
AGENTS_KEY = "agents"

_AT = re.compile(r"\{at:([A-Za-z_][A-Za-z0-9_\-]*)\}")


@dataclass(frozen=True, eq=False)
class AgentLayout:
    """Where the agents are in each joint state of a grid `shape`."""

    names: tuple[str, ...]
    kinds: tuple[str, ...]
    cells: np.ndarray  # int64 [n_agents, Q]
    paths: tuple[tuple[int, ...], ...]
    shape: tuple[int, int]

    @classmethod
    def from_meta(cls, meta: Mapping[str, Any] | None, shape: tuple[int, int] | None, where: str | None = None) -> AgentLayout | None:
        """The layout of a `meta["agents"]` entry, or None when there is none (a DataError
        for one that is malformed: an artifact edited by hand)."""
        if meta is None or shape is None:
            return None
        names = meta.get("names")
        problem = "meta `agents` must hold names, kinds, configs, cells and paths"
        if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
            raise DataError(problem, where=where)
        configs = meta.get("configs")
        if not isinstance(configs, int) or isinstance(configs, bool) or configs < 1:
            raise DataError(problem, where=where)
        try:
            cells = np.asarray(meta.get("cells"), dtype=np.int64).reshape(len(names), configs)
        except (TypeError, ValueError):
            raise DataError(problem, where=where) from None
        if cells.size and (cells.min() < 0 or cells.max() >= shape[0] * shape[1]):
            raise DataError("meta `agents` puts an agent outside the grid", where=where)
        kinds = meta.get("kinds") or ["walks"] * len(names)
        paths = meta.get("paths") or [[] for _ in names]
        if len(kinds) != len(names) or len(paths) != len(names):
            raise DataError(problem, where=where)
        return cls(
            names=tuple(names),
            kinds=tuple(str(k) for k in kinds),
            cells=cells,
            paths=tuple(tuple(int(c) for c in p) for p in paths),
            shape=(int(shape[0]), int(shape[1])),
        )

    @property
    def n_configs(self) -> int:
        return int(self.cells.shape[1])

    @property
    def n_cells(self) -> int:
        return self.shape[0] * self.shape[1]

    @property
    def n_states(self) -> int:
        return self.n_configs * self.n_cells

    def cell(self, world_state: int) -> int:
        """The robot's cell (`row * cols + col`) in a joint world state."""
        return int(world_state) % self.n_cells

    def config(self, world_state: int) -> int:
        return int(world_state) // self.n_cells

    def agent_cell(self, name: str, world_state: int) -> int:
        return int(self.cells[self.names.index(name), self.config(world_state)])

    def states_of(self, config: int) -> np.ndarray:
        """int64 [rows * cols]: the joint states of configuration `config`, by cell."""
        return np.arange(self.n_cells, dtype=np.int64) + int(config) * self.n_cells

    def place(self, cell: int) -> str:
        row, col = divmod(int(cell), self.shape[1])
        return f"({row}, {col})"

    def describe(self, world_state: int) -> str:
        """ "the person at (3, 3), the dog at (2, 2)": where every agent is."""
        q = self.config(world_state)
        return ", ".join(f"the {n.replace('_', ' ')} at {self.place(int(self.cells[i, q]))}" for i, n in enumerate(self.names))

    def fill(self, phrase: str, world_state: int) -> str:
        """`phrase` with each `{at:NAME}` replaced by that agent's cell in `world_state`."""
        if "{at:" not in phrase:
            return phrase

        def at(match: re.Match[str]) -> str:
            name = match.group(1)
            if name not in self.names:
                return match.group(0)
            return self.place(self.agent_cell(name, world_state))

        return _AT.sub(at, phrase)


def agent_configs(meta: Mapping[str, Any] | None) -> int:
    """How many copies of the grid a world with agents has (1 without agents)."""
    if not isinstance(meta, Mapping):
        return 1
    configs = meta.get("configs")
    return configs if isinstance(configs, int) and not isinstance(configs, bool) and configs >= 1 else 1


def strip_agents(phrase: str) -> str:
    """`phrase` without agent placeholders' values (`{at:NAME}` -> "nearby"), for a sentence
    about no particular state."""
    return _AT.sub("nearby", phrase)
