"""The stable code of every problem the language stage reports: one registry, so a test can list
them all (each needs a golden file in tests/errors/) and docs/language.md can name them.

A message's words may improve; its code does not change. `register` refuses an unknown code, so
a new message cannot be added without an entry here.
"""

from __future__ import annotations

#: code -> what it means. Grouped as the pipeline meets them: reading, parsing, checking.
CODES: dict[str, str] = {
    # reading a file or a string (loading.py)
    "no-such-file": "the path names no file",
    "is-directory": "the path is a directory",
    "permission-denied": "the file cannot be read",
    "unreadable-file": "the operating system refused to read the file",
    "name-too-long": "the file name is longer than the system allows",
    "not-regular-file": "a device, FIFO or socket instead of a file",
    "file-too-large": "the file is larger than a spec may be",
    "artifact-not-spec": "a compiled artifact (.npz) given where a spec is expected",
    "nul-byte": "the text holds a NUL byte (a binary file)",
    "not-utf8": "the file is not valid UTF-8",
    "utf16": "the file is UTF-16, not UTF-8",
    "lone-surrogate": "the text holds a lone surrogate, which no file can hold",
    "bidi-mark": "(warning) the text holds a bidirectional-text mark",
    # parsing (parser.py)
    "syntax": "a word or symbol the grammar does not allow here",
    "unclosed-string": "a string is never closed",
    "unclosed-map": "a map string is never closed",
    "single-quote": "a string in single quotes",
    "unexpected-character": "a character no token starts with",
    "number-too-large": "a number too large to use (or not finite)",
    "second-block": "a block given twice",
    "no-world": "a spec without a `world` block",
    "empty-file": "a spec with nothing in it",
    # the free-sentence preference (loading.parse_preference)
    "no-preference-match": "a sentence no preference of the language matches",
    "negated-preference": "a sentence that says what not to do",
    # checking the grid (checker.py)
    "second-map": "a grid with two maps",
    "size-and-map": "a grid with both a size and a map",
    "no-map-or-size": "a grid with neither a map nor a size",
    "grid-too-large": "a grid with more states than the limit (`--max-states`)",
    "agents-too-large": "a grid whose robot and moving agents together have more states than the limit (`--max-states`)",
    "empty-grid": "a grid size below one row or column",
    "empty-map": "a map without rows",
    "ragged-map": "map rows of different lengths",
    "map-not-ascii": "a map cell that is not an ASCII character",
    "undeclared-letter": "a map letter without a legend",
    "legend-letter-length": "a legend letter longer than one character",
    "legend-builtin-letter": "a legend for a built-in letter",
    "legend-letter-twice": "a legend letter declared twice",
    "legend-builtin-label": "a legend letter meaning `start` or `free`",
    "cell-outside-grid": "a cell outside the grid",
    "no-start": "a grid without a start",
    "second-start": "a grid with two starts",
    "no-goal": "a grid without a goal",
    "obstacle-and-goal": "a cell that is both an obstacle and a goal",
    "start-not-free": "a start on an obstacle or a goal",
    "builtin-label": "a `label` or `region` named like a built-in label",
    "label-defined-twice": "a label or region name used twice",
    "region-range-reversed": "a region range from high to low",
    "region-outside-grid": "a region outside the grid",
    "reward-twice": "a reward given twice",
    "reward-unknown-label": "a reward for an unknown label",
    # checking a gym world
    "gym-item-twice": "a gym option or label given twice",
    "gym-world": "a problem with the gym environment (worlds/gym.py)",
    # checking a MiniGrid world (minigrid_check.py, worlds/minigrid.py)
    "minigrid-world": "an unknown or non-MiniGrid id, or an environment or layout shieldlang cannot model",
    "minigrid-option": "an option the MiniGrid environment does not take, or of the wrong type",
    "minigrid-label": "a MiniGrid label of an unknown object type, or one that labels nothing",
    # checking a PRISM world (prism_check.py, worlds/prism.py)
    "prism-item-twice": "a constant or label of a PRISM world given twice",
    "prism-no-file": "the PRISM model's file is missing or cannot be read",
    "prism-no-stormpy": "a PRISM world without stormpy installed",
    "prism-syntax": "the PRISM model does not parse (at the model file's own line)",
    "prism-model-type": "a PRISM model that is not an MDP or a DTMC",
    "prism-constant": "a constant the model does not have, defines already, or of the wrong type",
    "prism-unbound-constant": "a constant the model leaves undefined and the spec does not bind",
    "prism-label": "a label that is neither the model's nor an expression over its variables",
    "prism-too-large": "a PRISM model whose variables span more states than the limit",
    "prism-build": "Storm cannot build the model (an update out of its variable's range, ...)",
    "prism-model": "a PRISM model shieldlang cannot use as a world (two choices of one action, ...)",
    # checking rules
    "lookahead-twice": "`lookahead` given twice",
    "lookahead-unsupported": "a lookahead other than 1",
    "lookahead-not-first": "`lookahead` after a safety rule",
    "probability-range": "a probability outside 0..1",
    "leave-grid-on-gym": "`never leave grid` in a gym world",
    "unknown-label": "a label name the world does not define",
    "transition-label-as-place": "a transition label where a place is needed",
    "place-label-as-transition": "a place label in `never take`",
    "no-transition-labels": "`never take` in a world without transition labels",
    "unknown-transition-label": "`never take` with an unknown transition label",
    "goal-preference-without-goal": "`prefer going towards goal` without a goal label",
    "avoiding-without-obstacle": "`prefer avoiding obstacles` without an obstacle label",
    # v2: parsing nested expressions, grid items, regions, agents, directions, rules over time
    "nested-too-deep": "a formula or region expression nested deeper than the limit",
    "moves-count": "`moves` other than 4 or 8",
    "moves-twice": "`moves` given twice",
    "slip-range": "a slip probability outside 0 <= P < 1",
    "slip-twice": "`slip` given twice",
    "once-reward-step": "`reward step N once` (every move pays `step`)",
    "once-reward-agent": "`reward NAME N once` for a moving agent (running into it is no place to visit)",
    "region-cycle": "regions defined from each other in a circle",
    "region-uses-agent": "a region expression naming an agent (agents move; regions are fixed)",
    "agent-twice": "two agents of one name",
    "agent-name-taken": "an agent named like a label or region",
    "agent-on-obstacle": "an agent's start or route on an obstacle",
    "agent-route-gap": "an agent's route with two consecutive cells that are not next to each other",
    "agent-start-not-on-route": "a walking agent whose start is not on its route",
    "agent-start-outside-region": "a wandering agent that starts outside its region",
    "direction-not-in-world": "a diagonal without `moves 8`, or `stay` without `with stay`",
    "enter-going-stay": "`never enter X going stay` (staying enters nothing)",
    "temporal-bound-too-large": "a count or step bound of a rule over time above the limit",
    "monitor-too-large": "rules over time whose monitors need more states than the limit",
    # checking templates (templates.py, shared with the runtime)
    "second-template": "a template kind given twice",
    "template-unclosed-brace": "a `{` without its `}`",
    "template-stray-brace": "a `}` without its `{`",
    "template-unknown-placeholder": "a placeholder that is not one of PLACEHOLDERS",
    "template-backslash-brace": "`\\{` or `\\}` instead of `{{` or `}}`",
}


def register(code: str) -> str:
    """`code`, after checking it is listed: a typo in a code is a bug, caught by any test."""
    if code not in CODES:
        raise KeyError(f"diagnostic code {code!r} is not in shieldlang.lang.codes.CODES")
    return code
