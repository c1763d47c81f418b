"""The language stage's resource limits, in a module without heavy imports (the command line
reads them for `--help`). Each is checked before the memory it guards is used."""

from __future__ import annotations

#: The default limit on a grid's states (rows x cols), checked before any array is allocated,
#: so a typo in a size (`world grid 100000 by 100000`) cannot take a shared machine's memory.
#: Raise it with `--max-states N` or `load(..., max_states=N)`.
DEFAULT_MAX_STATES = 4_000_000

#: The largest spec file read (a 2000 x 2000 map with spaces between cells is about 8 MB).
MAX_SPEC_BYTES = 32 * 1024 * 1024
