"""Contrastive explanations: the spec's templates, filled in for one decision.

The runtime shield decides *whether* an explanation is due (docs/design.md, "The runtime shield");
this module only renders one, and only when somebody reads `Decision.explanation`, so deciding
stays a table lookup. Everything it needs comes from the compiled tables and their `meta`:

    {chosen} {proposed} {preferred}   action names, `meta["actions"]`
    {consequence}                     `meta["consequences"][rule]`, `{cell}` replaced by the name
                                      of the violation state; `meta["winning_consequence"]` for
                                      rule -2 ("leaves the winning region")
    {preference}                      `meta["preference_phrases"][rule]`
    {state} {row} {col}               the current state: "(r, c)", r, c in a grid

In a world without rows and columns (a gym world whose meta has none) `{state}` renders
"state N" and the world counts as a single column: `{row}` is N and `{col}` is 0.

Tables over a product (a spec with history) index product states; every place name goes
through the product's world state, so an explanation says "(1, 2)", never "state 17".
`{{` and `}}` render a literal brace.
"""

from __future__ import annotations

from collections.abc import Mapping
from functools import cached_property
from typing import TYPE_CHECKING

from shieldlang.errors import DataError
from shieldlang.lang.spec import DEFAULT_TEMPLATES as SPEC_DEFAULT_TEMPLATES
from shieldlang.lang.templates import PLACEHOLDERS as PLACEHOLDERS  # re-exported: the renderer's placeholders
from shieldlang.lang.templates import TemplateProblem, parse_template
from shieldlang.tables.compiled import LEAVES_WINNING, CompiledTables
from shieldlang.tables.render import FALLBACK_WINNING_CONSEQUENCE, consequence_phrase
from shieldlang.worlds.model import describe_state

if TYPE_CHECKING:
    from shieldlang.runtime.why import WhyExplainer

#: The three explanation kinds, in the order of their codes in `BatchDecision` (code 0 is none).
EXPLANATION_KINDS: tuple[str, ...] = ("unsafe", "preferred", "blocked")


#: The spec's default templates (`shieldlang.lang.spec` owns them), keyed by kind name, so
#: hand-built tables without templates still explain themselves.
DEFAULT_TEMPLATES: Mapping[str, str] = {kind.value: text for kind, text in SPEC_DEFAULT_TEMPLATES.items()}

#: A compiled template: literal text and placeholder names, alternating (literal first).
Compiled = tuple[tuple[str, ...], tuple[str, ...]]


def compile_template(text: str, kind: str = "template") -> Compiled:
    """Split `text` into literals and placeholders once, so rendering is a join.

    The split is the language's own (`shieldlang.lang.templates`), so the checker and the
    renderer give one verdict. Raises DataError on a template the checker refuses: an artifact
    whose templates the checker would have refused is not rendered half-way.
    """
    parsed = parse_template(text)
    if isinstance(parsed, TemplateProblem):
        raise DataError(
            f"the {kind} explanation template: {parsed.message} (at character {parsed.start + 1})",
            hint=parsed.hint,
            code=parsed.code,
        )
    return parsed.literals, parsed.names


def render_compiled(template: Compiled, values: Mapping[str, str]) -> str:
    literals, names = template
    parts = [literals[0]]
    for name, literal in zip(names, literals[1:]):
        parts.append(values[name])
        parts.append(literal)
    return "".join(parts)


def render_template(text: str, values: Mapping[str, str]) -> str:
    """Render one template string with the given placeholder values (all must be present)."""
    return render_compiled(compile_template(text), values)


class Explainer:
    """Renders explanations and consequence phrases from one set of compiled tables."""

    def __init__(self, tables: CompiledTables) -> None:
        meta = tables.meta  # typed and checked once (`Meta.from_json`)
        self.action_names: tuple[str, ...] = _names(meta.actions, tables.n_actions)
        #: (rows, cols) of the world's own states (the cells), also for tables over a product
        self.shape: tuple[int, int] | None = tables.world_shape
        product = tables.product
        self._world_of: list[int] | None = None if product is None else product.world_state.tolist()
        #: a grid with moving agents: its world states are a cell and where the agents are
        self._agents = tables.agents
        self.templates: dict[str, str] = {**DEFAULT_TEMPLATES, **dict(meta.templates.items())}
        self._compiled: dict[str, Compiled] = {k: compile_template(t, k) for k, t in self.templates.items()}
        self.consequences: tuple[str, ...] = meta.consequences
        self.winning_consequence: str = meta.winning_consequence or FALLBACK_WINNING_CONSEQUENCE
        self.preference_phrases: tuple[str, ...] = meta.preference_phrases or tuple(
            r.removeprefix("prefer ") for r in meta.preference_rules
        )
        self._tables = tables
        self._witnesses: WhyExplainer | None = None
        # Phrases a world gives its actions and states (Taxi's), when the meta holds them.
        self._action_phrases = _phrases(meta.extra.get("action_phrases"), tables.n_actions)
        n_world = tables.n_states if product is None else product.n_world_states
        self._state_phrases = _phrases(meta.extra.get("state_phrases"), n_world)
        # MiniGrid's: "I turned right instead of moving forward", "I could not move forward".
        self._action_past = _phrases(meta.extra.get("action_past"), tables.n_actions)
        self._action_base = _phrases(meta.extra.get("action_base"), tables.n_actions)
        grid = meta.extra.get("minigrid")
        cells = grid.get("cell") if isinstance(grid, dict) else None
        self._minigrid_cells: list[int] | None = [int(c) for c in cells] if isinstance(cells, list) and len(cells) == n_world else None
        self._minigrid_width = int(grid.get("width", 1)) if self._minigrid_cells is not None and isinstance(grid, dict) else 1

    # Plain lists: rendering indexes one cell at a time, numpy scalars would be slower. Built
    # on the first explanation, not with the shield (a million-state product's lists take
    # seconds, and most shields explain only a few states).

    @cached_property
    def _violation(self) -> list[list[int]]:
        return self._tables.violation.tolist()  # type: ignore[no-any-return]

    @cached_property
    def _violation_state(self) -> list[list[int]]:
        return self._tables.violation_state.tolist()  # type: ignore[no-any-return]

    @cached_property
    def _preference_rule(self) -> list[int]:
        return self._tables.preference_rule.tolist()  # type: ignore[no-any-return]

    # ------------------------------------------------------------------ pieces

    def action_name(self, action: int) -> str:
        if 0 <= action < len(self.action_names):
            return self.action_names[action]
        return str(action)

    def world_state(self, state: int) -> int:
        """The world state of a table state (itself when the tables are over the world)."""
        world_of = self._world_of
        if world_of is None or not 0 <= state < len(world_of):
            return int(state)
        return world_of[state]

    def state_name(self, state: int) -> str:
        """How sentences name table state `state`: its world state's cell or phrase."""
        return self.world_state_name(self.world_state(state))

    def world_state_name(self, world_state: int) -> str:
        """How sentences name a world state: "(r, c)" in a grid, the world's phrase, "state N"."""
        if self._state_phrases is not None and 0 <= world_state < len(self._state_phrases):
            return self._state_phrases[world_state]
        if self._agents is not None:
            return self._agents.place(self._agents.cell(world_state))
        return describe_state(int(world_state), self.shape)

    def action_phrase(self, action: int) -> str:
        """How a sentence says taking `action`: the world's phrase ("dropping off the
        passenger"), else "going NAME"."""
        if self._action_phrases is not None and 0 <= action < len(self._action_phrases):
            return self._action_phrases[action]
        return f"going {self.action_name(action)}"

    def consequence_rule(self, state: int, action: int) -> int:
        """The safety rule index behind `(state, action)`: >= 0, -2 (leaves winning), -1 none."""
        return int(self._violation[state][action])

    def unoffered(self, state: int, action: int) -> bool:
        """Whether the state does not offer the action at all (a PRISM model's state with no
        enabled command of that label): the tables mark it unsafe, leaving the winning region,
        at no state (every other unsafe pair names the state where its violation happens)."""
        return (
            self._violation[state][action] == LEAVES_WINNING
            and self._violation_state[state][action] < 0
            and not bool(self._tables.safe[state, action])
        )

    def consequence(self, state: int, action: int) -> str:
        """What taking `action` in `state` would do, as a phrase after "would". A move that
        only leaves the winning region names its witness when the tables carry one ("lead to
        (2, 2), from where every way on would, within 2 moves, enter an obstacle ...")."""
        if self.unoffered(state, action):
            return f"be impossible: this state offers no {self.action_name(action)}"
        if self._violation[state][action] == LEAVES_WINNING and self._tables.has_witnesses:
            witnesses = self._witnesses
            if witnesses is None:
                from shieldlang.runtime.why import WhyExplainer

                witnesses = self._witnesses = WhyExplainer(self._tables, self, self._tables.preferred)
            return witnesses.consequence(state, action)
        where = self._violation_state[state][action]
        at = where if where >= 0 else state
        phrase = consequence_phrase(self._violation[state][action], self.state_name(at), self.consequences, self.winning_consequence)
        return self._fill_agents(phrase, at)

    def _fill_agents(self, phrase: str, state: int) -> str:
        """Where each agent a phrase names (`{at:NAME}`) may be, in table state `state`."""
        if self._agents is None:
            return phrase
        return self._agents.fill(phrase, self.world_state(state))

    def consequence_of(self, rule: int, where: int, *, place: bool = True) -> str:
        """The phrase of violation code `rule` happening at state `where`; `place=False`
        leaves the place out ("enter an obstacle", for a sentence that names it elsewhere)."""
        if not place and 0 <= rule < len(self.consequences):
            return self._fill_agents(self.consequences[rule].replace(" at {cell}", "").replace("{cell}", self.state_name(where)), where)
        return self._fill_agents(consequence_phrase(rule, self.state_name(where), self.consequences, self.winning_consequence), where)

    def preference(self, state: int, preferred: int) -> str:
        """The words `{preference}` renders: the phrase of the rule that chose `preferred`."""
        rule = self._preference_rule[state]
        if 0 <= rule < len(self.preference_phrases):
            return self.preference_phrases[rule]
        if preferred >= 0:
            return f"going {self.action_name(preferred)}"
        return "another action"

    # ------------------------------------------------------------------ whole explanations

    def values(self, kind: str, state: int, chosen: int, proposed: int, preferred: int) -> dict[str, str]:
        """Every placeholder's value for one decision (all of them, whatever the template uses)."""
        if self._agents is not None:
            row, col = divmod(self._agents.cell(self.world_state(int(state))), self._agents.shape[1])
        elif self.shape is not None:
            row, col = divmod(self.world_state(int(state)), self.shape[1])
        elif self._minigrid_cells is not None:  # MiniGrid: row y, column x of the agent's cell
            row, col = divmod(self._minigrid_cells[self.world_state(int(state))], self._minigrid_width)
        else:
            row, col = self.world_state(int(state)), 0
        if kind == "unsafe":
            consequence = self.consequence(state, proposed)
        elif kind == "blocked" and preferred >= 0:
            consequence = self.consequence(state, preferred)
        else:
            consequence = ""
        return {
            "chosen": self.action_name(chosen),
            "proposed": self.action_name(proposed),
            "preferred": self.action_name(preferred) if preferred >= 0 else "nowhere",
            "consequence": consequence,
            "preference": self.preference(state, preferred),
            "state": self.state_name(state),
            "row": str(row),
            "col": str(col),
        }

    def render(self, kind: str, state: int, chosen: int, proposed: int, preferred: int) -> str:
        """The explanation of `kind` ("unsafe", "preferred" or "blocked") for one decision."""
        template = self._compiled.get(kind)
        if template is None:
            raise DataError(f"no explanation kind {kind!r}", hint="kinds: unsafe, preferred, blocked")
        values = self.values(kind, state, chosen, proposed, preferred)
        if self._action_phrases is None:
            return render_compiled(template, values)
        return self._render_phrased(template, values, {"chosen": chosen, "proposed": proposed, "preferred": preferred})

    def _render_phrased(self, template: Compiled, values: Mapping[str, str], actions: Mapping[str, int]) -> str:
        """Render with the world's action phrases: "going {proposed}" says "dropping off the
        passenger" where the world has a phrase for it, not "going dropoff"."""
        literals, names = template
        parts = [literals[0]]
        for name, literal in zip(names, literals[1:]):
            action = actions.get(name, -1)
            if action >= 0 and parts[-1].endswith("going "):
                parts[-1] = parts[-1][: -len("going ")]
                parts.append(self.action_phrase(action))
            elif action >= 0 and self._action_past is not None and self._action_base is not None and parts[-1].endswith(_VERB_SLOTS):
                # Worlds whose actions are not moves (MiniGrid's turns): "went {chosen}" says
                # "turned right", "instead of {proposed}" "instead of moving forward", "go
                # {preferred}" "move forward".
                slot = next(w for w in _VERB_SLOTS if parts[-1].endswith(w))
                if slot == "instead of ":
                    parts.append(self.action_phrase(action))
                else:
                    parts[-1] = parts[-1][: -len(slot.lstrip())]
                    parts.append((self._action_past if slot == "went " else self._action_base)[action])
            else:
                parts.append(values[name])
            parts.append(literal)
        return "".join(parts)


#: The words before an action placeholder that a world's verb phrases replace (`_render_phrased`).
_VERB_SLOTS = ("went ", "instead of ", " go ")


def _phrases(value: object, count: int) -> tuple[str, ...] | None:
    """A meta phrase list, used only when it is one string per action (or state)."""
    if isinstance(value, list) and len(value) == count and all(isinstance(v, str) for v in value):
        return tuple(value)
    return None


def _names(actions: tuple[str, ...] | None, n_actions: int) -> tuple[str, ...]:
    if not actions:
        return tuple(str(a) for a in range(n_actions))
    if len(actions) != n_actions:
        raise DataError(f"meta `actions` names {len(actions)} actions but the tables have {n_actions}")
    return actions
