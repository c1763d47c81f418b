"""The studio's two targets (issue 18): a page load under 300 ms locally, and a 300-episode
training on a 10 x 10 map whose first moves reach the page within 1 s.

- page load: headless chromium (Debian's, as in the browser tests) opens the studio served by
  uvicorn on 127.0.0.1, from navigation to the page ready (its files, `/api/config` and the
  first `/api/build` answered and drawn); best of five fresh pages; and the server's share, the
  same six requests one after another without a browser;
- training: POST /api/train with a 10 x 10 map (a wall with a gap, the clockwise preference,
  condition L3, 300 episodes), timed from the request to the first episode's line of the
  stream and to the last; best of three.
"""

from __future__ import annotations

import http.client
import json
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from shieldlang.studio.server import create_app  # noqa: E402
from tests.studio_helpers import served  # noqa: E402

CHROMIUM = "/usr/bin/chromium"
MAP_10 = """shield "bench-10"

world grid {
  map \"\"\"
    . . . . . . . . . G
    . . . . . . . . . .
    . . # # # # # . . .
    . . . . . . # . . .
    . . . . . . # . . .
    . . # . . . # . . .
    . . # . . . . . . .
    . . # # # # . . . .
    . . . . . . . . . .
    S . . . . . . . . .
  \"\"\"
}

safety {
  never enter obstacle
  never leave grid
}

preferences {
  prefer avoiding obstacles clockwise
}
"""


def _page_load(base: str) -> float | None:
    if not Path(CHROMIUM).exists():
        return None
    from playwright.sync_api import sync_playwright

    args = [
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
    ]
    best = float("inf")
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=CHROMIUM, args=args)
        try:
            for _ in range(5):
                context = browser.new_context()
                page = context.new_page()
                started = time.perf_counter()
                page.goto(base)
                page.wait_for_selector("body[data-ready=true]")
                best = min(best, time.perf_counter() - started)
                context.close()
        finally:
            browser.close()
    return best


def _page_requests(base: str) -> float:
    """The page's requests one after another, as the server answers them (no browser)."""
    host, port = base.removeprefix("http://").rstrip("/").split(":")
    drawing = {
        "rows": 5,
        "cols": 6,
        "start": [4, 0],
        "goal": [0, 5],
        "obstacles": [[1, 2], [1, 3], [2, 2], [3, 2], [3, 4]],
        "preference": "clockwise",
    }
    requests = [("GET", path, None) for path in ("/", "/static/style.css", "/static/studio.js", "/static/board.js", "/api/config")]
    requests.append(("POST", "/api/build", json.dumps({"drawing": drawing}).encode()))
    best = float("inf")
    for _ in range(5):
        started = time.perf_counter()
        for method, path, body in requests:
            connection = http.client.HTTPConnection(host, int(port), timeout=30)
            connection.request(method, path, body, {"Content-Type": "application/json"})
            response = connection.getresponse()
            response.read()
            assert response.status == 200, path
            connection.close()
        best = min(best, time.perf_counter() - started)
    return best


def _first_moves(base: str) -> tuple[float, float]:
    host, port = base.removeprefix("http://").rstrip("/").split(":")
    body = json.dumps({"source": MAP_10, "condition": "L3", "episodes": 300, "seed": 0}).encode()
    first_best = whole_best = float("inf")
    for _ in range(3):
        connection = http.client.HTTPConnection(host, int(port), timeout=60)
        started = time.perf_counter()
        connection.request("POST", "/api/train", body, {"Content-Type": "application/json"})
        response = connection.getresponse()
        first = None
        for line in response:
            if first is None and json.loads(line)["type"] == "episode":
                first = time.perf_counter() - started
        whole = time.perf_counter() - started
        connection.close()
        assert first is not None
        first_best, whole_best = min(first_best, first), min(whole_best, whole)
    return first_best, whole_best


def run() -> list[dict[str, Any]]:
    rows: list[dict[str, Any]] = []
    with served(create_app()) as base:
        load = _page_load(base)
        if load is not None:
            rows.append(
                {
                    "benchmark": "studio",
                    "figure": "page load: navigation to the page ready (chromium)",
                    "value": load * 1000,
                    "unit": "ms",
                    "target": 300,
                }
            )
        served_in = _page_requests(base)
        first, whole = _first_moves(base)
    rows.append(
        {
            "benchmark": "studio",
            "figure": "page load: the server's share (HTML, 3 files, config, first build)",
            "value": served_in * 1000,
            "unit": "ms",
            "target": None,
        }
    )
    rows.append(
        {
            "benchmark": "studio",
            "figure": "10 x 10 map, 300 episodes: first moves streamed",
            "value": first * 1000,
            "unit": "ms",
            "target": 1000,
        }
    )
    rows.append({"benchmark": "studio", "figure": "10 x 10 map, 300 episodes: whole stream", "value": whole, "unit": "s", "target": None})
    return rows


if __name__ == "__main__":
    for row in run():
        print(f"{row['figure']:<60} {row['value']:>10.1f} {row['unit']:<4} target {row['target'] or '-'}")
