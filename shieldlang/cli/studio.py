"""`shieldlang studio [--study STUDY]`: the local web page, and the study mode."""

from __future__ import annotations

import argparse
import sys

from shieldlang.cli import arguments

DESCRIPTION = """\
Serve the studio on this machine: a web page where you draw a grid (obstacles, start, goal),
pick one of the paper's four preferences or type one sentence, choose a condition and watch the
robot learn with the shield's explanations. The spec the page builds is checked live and can be
downloaded; training runs what `shieldlang run` runs.

With --study, run a within-subjects study instead: participants enter a code, meet the study's
conditions in a counterbalanced order and answer its questionnaires; every answer is stored in
the SQLite file of --db the moment it is given, so a participant can resume after a crash. An
admin page (its token is printed at start) shows progress and exports CSV for
`shieldlang analyze`.

The server listens on 127.0.0.1 (this machine only) unless --host says otherwise, on a free
port unless --port; it prints the address and opens nothing by itself.
"""

EPILOG = """\
examples:
  shieldlang studio                                 the free studio at http://127.0.0.1:PORT/
  shieldlang studio --port 8000
  shieldlang studio --study paper --db paper-study.db   the paper's study (shipped)
  shieldlang studio --study my-study.toml --db my.db

exit codes: 0 stopped with Ctrl-C, 1 an error in the study file or the database (reported), 2 usage.
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--study", metavar="STUDY", help="a study file (.toml), or `paper` for the paper's study")
    parser.add_argument("--db", metavar="PATH", help="the study's SQLite file (default: STUDY-NAME.db in this directory)")
    parser.add_argument("--host", default="127.0.0.1", help="the address to listen on (default: 127.0.0.1, this machine only)")
    parser.add_argument("--port", type=_port, default=0, help="the port (default: a free one)")
    parser.add_argument("--admin-token", metavar="TOKEN", help="the admin page's token (default: a new random one, printed)")


def _port(text: str) -> int:
    value = arguments.whole_number(text)
    if not 0 <= value <= 65535:
        raise argparse.ArgumentTypeError(f"a port is from 0 to 65535, got {value}")
    return value


def run(args: argparse.Namespace) -> int:
    import secrets
    from pathlib import Path

    from shieldlang.studio.server import LOCAL_HOSTS, create_app, serve

    local = args.host in ("127.0.0.1", "localhost", "::1")
    hosts = LOCAL_HOSTS if local else ("*",)

    if args.study is None:
        if args.db or args.admin_token:
            print("shieldlang studio: --db and --admin-token belong to --study", file=sys.stderr)
            return 2
        app = create_app(allowed_hosts=hosts)

        def ready(url: str) -> None:
            print(f"shieldlang studio at {url}  (Ctrl-C stops it)", flush=True)

    else:
        from shieldlang.studio.store import Store
        from shieldlang.studio.study import load_study, resolve_study_path

        study = load_study(args.study)
        fixed = study.map.spec
        if fixed is not None:
            from shieldlang.lang.loading import load

            load(fixed)  # the map every participant sees: its errors (a grid too large) before serving
        db = args.db or f"{resolve_study_path(args.study).stem}-study.db"
        store = Store(db, study.source)
        token = args.admin_token or secrets.token_urlsafe(16)
        app = create_app(study, store, token, hosts)
        people = len(store.participants())

        def ready(url: str) -> None:
            print(
                f"study {study.title!r}: {len(study.conditions)} conditions, answers in {Path(db).resolve()} ({people} participants so far)"
            )
            print(f"participants: {url}")
            print(f"admin:        {url}admin?token={token}")
            print(f"admin token:  {token}", flush=True)

    if not local:
        print(f"warning: listening on {args.host}: other machines can reach the studio", file=sys.stderr)
    serve(app, args.host, args.port, ready)
    return 0
