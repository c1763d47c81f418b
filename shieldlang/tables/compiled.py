"""The compiled tables: everything the runtime shield needs, and nothing of the spec text.

This is the contract between the compiler (which fills it), the artifact (which stores it) and
the runtime (which reads it). See docs/design.md, "The compiled artifact".
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

FORMAT = "shieldlang/1"

#: `violation` value of a pair that breaks no rule itself but leaves the winning region.
LEAVES_WINNING = -2
NO_VIOLATION = -1


@dataclass(frozen=True, eq=False)
class CompiledTables:
    """The arrays of docs/design.md, plus `violation_state`.

    safe             bool  [S, A]  the safe actions of each state
    winning          bool  [S]     the state is in the winning region
    preferred        int16 [S]     the preferred action, -1 none
    preference_rule  int16 [S]     index of the preference rule that chose it, -1 none
    violation        int16 [S, A]  first safety rule the pair violates; -1 none; -2 only
                                   "leaves the winning region"
    violation_state  int32 [S, A]  the state where that violation happens (the bad successor;
                                   `s` itself for forbidden moves); -1 none. Explanations name it.
    terminal         bool  [S]     terminal states
    meta             dict          JSON-able; keys below

    meta keys: format, name, spec_sha256, world ({"kind": "grid", "rows", "cols"} or
    {"kind": "gym", "id", "options"}), actions (names in index order), lookahead (null or 1),
    safety_rules (canonical text of each rule), consequences (one phrase per safety rule, may
    hold `{cell}`, the name of `violation_state`), winning_consequence (the phrase for -2),
    preference_rules (canonical text), preference_phrases (the words `{preference}` renders,
    e.g. "avoiding obstacles clockwise"), templates ({"unsafe", "preferred", "blocked"}).
    """

    safe: np.ndarray
    winning: np.ndarray
    preferred: np.ndarray
    preference_rule: np.ndarray
    violation: np.ndarray
    violation_state: np.ndarray
    terminal: np.ndarray
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def n_states(self) -> int:
        return int(self.safe.shape[0])

    @property
    def n_actions(self) -> int:
        return int(self.safe.shape[1])

    @property
    def shape(self) -> tuple[int, int] | None:
        world = self.meta.get("world", {})
        if world.get("kind") == "grid":
            return int(world["rows"]), int(world["cols"])
        return None

    @property
    def action_names(self) -> tuple[str, ...]:
        names = self.meta.get("actions")
        if names:
            return tuple(names)
        return tuple(str(a) for a in range(self.n_actions))
