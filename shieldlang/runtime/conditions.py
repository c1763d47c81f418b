"""Learning conditions: what stands between an agent and its world, as one class.

The paper's four presets, and the unshielded baseline:

    L1  shield, preferences on,  explanations off
    L2  shield, preferences off, explanations off
    L3  shield, preferences on,  explanations on
    L4  shield, preferences off, explanations on
    none  no shield at all (the paper's "traditional RL", the baseline of its reward plot)

The safety shield is on in all four L conditions; they differ only in the two switches of
`Shield`. Names are case-insensitive ("l3" is L3). The experiment's comparison lines (`north`,
`clockwise`, ...) are conditions too, each with the single preference rule it swaps in
(`shieldlang.experiment.compare.condition`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from shieldlang.errors import DataError, did_you_mean
from shieldlang.lang.syntax import PreferenceRule

if TYPE_CHECKING:
    from shieldlang.runtime.shield import Shield


@dataclass(frozen=True, slots=True)
class Condition:
    """One condition: whether the shield runs, its two switches, and (for the experiment's
    preference lines) the single preference rule that replaces the spec's own."""

    name: str
    shielded: bool
    preferences: bool
    explanations: bool
    description: str
    rule: PreferenceRule | None = None
    """the single preference rule swapped in; None keeps the spec's own rules"""

    @property
    def label(self) -> str:
        """The legend text: `north: prefer going north`."""
        return f"{self.name}: {self.description}"

    def apply(self, shield: Shield | None) -> Shield | None:
        """The shield to use under this condition: None for `none`, else `shield` with the
        condition's switches (a new object; `shield` itself is not changed)."""
        if not self.shielded or shield is None:
            return None
        return shield.with_options(preferences=self.preferences, explanations=self.explanations)


L1 = Condition("L1", True, True, False, "preferences, no explanations")
L2 = Condition("L2", True, False, False, "safety only: no preferences, no explanations")
L3 = Condition("L3", True, True, True, "preferences and explanations")
L4 = Condition("L4", True, False, True, "explanations, no preferences")
NONE = Condition("none", False, False, False, "no shield (traditional RL)")

CONDITIONS: dict[str, Condition] = {c.name: c for c in (L1, L2, L3, L4, NONE)}


def parse_condition(name: str | Condition) -> Condition:
    """The preset called `name` ("L1".."L4", "none"; any case). DataError with a hint otherwise."""
    if isinstance(name, Condition):
        return name
    text = str(name).strip()
    for key, condition in CONDITIONS.items():
        if text.lower() == key.lower():
            return condition
    guess = did_you_mean(text, CONDITIONS)
    raise DataError(
        f"unknown condition {text!r}",
        hint=(guess + " " if guess else "") + "conditions: " + ", ".join(f"{c.name} ({c.description})" for c in CONDITIONS.values()),
    )
