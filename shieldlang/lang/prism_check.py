"""Checking a `world prism` block: the checker's one call into the PRISM world (worlds/prism.py).

`check_prism_world` reads and builds the model (Storm does; the build is cached, so the
compiler does not repeat it) and returns the label names a rule may use, with a positioned
diagnostic for each problem: a missing file (the path is relative to the spec file), a PRISM
syntax error (at the PRISM file's own line and column, quoting its line), a constant the model
leaves unbound (named, with `constant NAME VALUE` as the hint), a model that is not an MDP or a
DTMC, a label that is neither one of the model's nor an expression over its variables, a model
too large for `max_states`, and stormpy missing (how to install it).

stormpy and the world module are imported only here and only when a spec has a `world prism`.
"""

from __future__ import annotations

from shieldlang.errors import Diagnostic, Span, diagnostic_at
from shieldlang.lang.codes import register
from shieldlang.lang.limits import DEFAULT_MAX_STATES
from shieldlang.lang.syntax import ConstantDecl, PrismLabel, PrismWorld, RegionAlgebra


def check_prism_world(
    world: PrismWorld, source: str, filename: str, *, max_states: int = DEFAULT_MAX_STATES
) -> tuple[frozenset[str], list[Diagnostic]]:
    """The label (and region) names of the block, and every problem found in it."""
    diagnostics: list[Diagnostic] = []

    def error(code: str, span: Span, message: str, hint: str | None = None) -> None:
        diagnostics.append(diagnostic_at(source, filename, span, message, hint, code=register(code)))

    names: set[str] = set()
    seen: dict[tuple[str, str], Span] = {}
    for item in world.items:
        kind = "constant" if isinstance(item, ConstantDecl) else "label"
        key = (kind, item.name)
        where = item.name_span if isinstance(item, (ConstantDecl, PrismLabel)) else item.span
        if key in seen:
            error("prism-item-twice", where, f"`{kind} {item.name}` is given twice", f"the first is at line {seen[key].line}")
            continue
        seen[key] = item.span
        if isinstance(item, (PrismLabel, RegionAlgebra)):
            names.add(item.name)
    if not world.path.strip():
        error("prism-no-file", world.path_span, "the `world prism` block names no file", 'e.g. `world prism "robot.prism" { ... }`')
        return frozenset(names), diagnostics

    from shieldlang.worlds.prism import PrismWorldError, check_span, model_path, prism_table, read_model_text

    try:
        prism_table(world, filename, max_states=max_states)
    except PrismWorldError as problem:
        code = register(problem.code)
        if problem.prism_line is not None:
            # A syntax error of the PRISM file: point into that file, quoting its own line.
            path = model_path(world, filename)
            try:
                text = read_model_text(path)
            except PrismWorldError:
                text = ""
            column = problem.prism_column or 1
            span = Span(problem.prism_line, column, problem.prism_line, column + 1)
            diagnostics.append(diagnostic_at(text, str(path), span, problem.message, problem.hint, code=code))
        else:
            span = check_span(world, problem.item)
            if problem.expression_column is not None and span.line == span.end_line:
                column = span.column + problem.expression_column  # past the opening quote
                span = Span(span.line, column, span.line, column + 1)
            diagnostics.append(diagnostic_at(source, filename, span, problem.message, problem.hint, code=code))
    return frozenset(names), diagnostics
