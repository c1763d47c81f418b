"""When to explain: the explanation policy, one setting shared by `run`, the wrapper and the API.

A shield marks an explanation *due* whenever it changes something (docs/runtime.md); a person
cannot read one every step. The policy decides which due explanations are shown:

    every     every due explanation
    episode   each distinct explanation once per episode
    first     each distinct explanation the first time in the run (optionally at most `cap`
              distinct ones; the rest are counted in `held_back`)
    surprise  only where the executed action differs from what the preference alone would
              predict (the preferred action where the state has one, else the proposal), each
              distinct one once per episode
    off       none
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from shieldlang.errors import DataError, did_you_mean

if TYPE_CHECKING:
    from shieldlang.runtime.shield import Decision

#: The policies, in the order `--explain` lists them.
POLICIES: tuple[str, ...] = ("first", "episode", "every", "surprise", "off")


class ExplanationPolicy:
    """Which due explanations to show (module docstring); `admit` once per decision."""

    def __init__(self, mode: str = "episode", *, cap: int | None = None) -> None:
        if mode not in POLICIES:
            hint = did_you_mean(str(mode), POLICIES, known="policies")
            raise DataError(f"no explanation policy {mode!r}", hint=hint or "policies: " + ", ".join(POLICIES))
        if cap is not None and (isinstance(cap, bool) or not isinstance(cap, int) or cap < 1):
            raise DataError(f"cap must be a whole number >= 1, or None, got {cap!r}")
        self.mode = mode
        self.cap = cap
        self._seen: set[str] = set()
        self._held_back: set[str] = set()
        self._episode: int | None = None

    @property
    def held_back(self) -> int:
        """Distinct explanations not shown because of `cap`."""
        return len(self._held_back)

    def new_episode(self) -> None:
        """Start an episode: `episode` and `surprise` show each explanation again."""
        if self.mode in ("episode", "surprise"):
            self._seen.clear()

    def admit(self, decision: Decision, episode: int | None = None) -> bool:
        """Whether to show `decision`'s explanation (False when none is due). With `episode`
        given, a change of episode number starts a new episode."""
        if episode is not None and episode != self._episode:
            self._episode = episode
            self.new_episode()
        if self.mode == "off" or decision.explanation_kind is None:
            return False
        if self.mode == "surprise" and decision.action == (decision.preferred if decision.preferred >= 0 else decision.proposed):
            return False
        if self.mode == "every":
            return True
        text = decision.explanation
        if text is None or text in self._seen or text in self._held_back:
            return False
        if self.cap is not None and len(self._seen) >= self.cap:
            self._held_back.add(text)
            return False
        self._seen.add(text)
        return True
