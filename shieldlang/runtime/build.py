"""`compile`: a spec, or a path to one, all the way to a runtime `Shield`, in one call.

It lives in the runtime stage because it is the one call that spans every stage below it:
load (lang), world model and synthesis (synthesis), tables, and the `Shield` that decides.
"""

from __future__ import annotations

import os

from shieldlang.lang.loading import load
from shieldlang.lang.spec import Spec
from shieldlang.runtime.shield import Shield
from shieldlang.synthesis.compiler import compile_tables, strict_error


def compile(  # noqa: A001 - the public name docs/design.md fixes
    spec: Spec | str | os.PathLike[str],
    *,
    preferences: bool = True,
    explanations: bool = True,
    strict: bool = False,
    seed: int | None = None,
) -> Shield:
    """Compile a spec (or a `.shield` path) into a runtime `Shield`.

    `strict=True` raises SpecError when the compiler has any warning, the warnings turned
    into errors.
    """
    if not isinstance(spec, Spec):
        spec = load(spec)
    result = compile_tables(spec)
    if strict and result.diagnostics:
        raise strict_error(result.diagnostics)
    return Shield(result.tables, preferences=preferences, explanations=explanations, seed=seed)
