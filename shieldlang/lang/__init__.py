"""The language: text to a checked `Spec`.

Grammar (`grammar.lark`), syntax tree (`syntax`), parser (`parser`), checker (`checker`),
canonical printer (`printer`), loading (`loading`), the checked spec (`spec`) and the
one-sentence preference parser. Nothing here knows about worlds, tables or agents.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from shieldlang._lazy import lazy_exports

if TYPE_CHECKING:
    from shieldlang.lang.checker import check
    from shieldlang.lang.loading import load, load_builtin, loads, parse_preference
    from shieldlang.lang.parser import parse
    from shieldlang.lang.printer import format_spec
    from shieldlang.lang.spec import GridLayout, Spec

__all__ = [
    "GridLayout",
    "Spec",
    "check",
    "format_spec",
    "load",
    "load_builtin",
    "loads",
    "parse",
    "parse_preference",
]

__getattr__ = lazy_exports(
    __name__,
    {
        "GridLayout": "spec",
        "Spec": "spec",
        "check": "checker",
        "format_spec": "printer",
        "load": "loading",
        "load_builtin": "loading",
        "loads": "loading",
        "parse": "parser",
        "parse_preference": "loading",
    },
)
