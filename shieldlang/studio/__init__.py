"""The study kit: `shieldlang studio` (a local web page that draws a grid, trains a shielded robot
and shows its explanations), its study mode (the paper's within-subjects protocol, answers in
SQLite) and `shieldlang analyze` (the paper's statistics and figures).

Modules: `grids` (the page's drawing to spec text and back, checked by the real checker),
`training` (what `shieldlang run` runs, streamed as events), `latin` (counterbalancing),
`study` (the study file), `store` (SQLite), `server` (the Starlette app), `analysis` and
`charts` (`shieldlang analyze`). Starlette, uvicorn and scipy are imported only by the modules
that need them (the `studio` extra).
"""
