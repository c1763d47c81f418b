"""Running the studio for tests: in a thread of this process (API tests), or as the command a
researcher types (browser and kill-restart tests); and a tiny JSON client on urllib."""

from __future__ import annotations

import http.cookiejar
import json
import os
import signal
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from tests.conftest import ROOT, shieldlang_command

PAPER_STUDY = ROOT / "shieldlang" / "studio" / "studies" / "paper.toml"
PAPER_DRAWING = {
    "rows": 5,
    "cols": 6,
    "start": [4, 0],
    "goal": [0, 5],
    "obstacles": [[1, 2], [1, 3], [2, 2], [3, 2], [3, 4]],
    "preference": "clockwise",
}


def quick_study(folder: Path, episodes: int = 6) -> Path:
    """The paper's study file with fewer episodes per condition, so tests watch quickly."""
    text = PAPER_STUDY.read_text(encoding="utf-8").replace("episodes = 60", f"episodes = {episodes}")
    assert f"episodes = {episodes}" in text
    path = folder / "quick.toml"
    path.write_text(text, encoding="utf-8")
    return path


@contextmanager
def served(app: Any) -> Iterator[str]:
    """`app` on 127.0.0.1 at a free port, in a thread; yields the base URL."""
    import socket

    import uvicorn

    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    port = sock.getsockname()[1]
    server = uvicorn.Server(uvicorn.Config(app, log_level="warning", access_log=False))
    thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
    thread.start()
    deadline = time.monotonic() + 10
    while not server.started:
        assert time.monotonic() < deadline, "the server did not start"
        time.sleep(0.02)
    try:
        yield f"http://127.0.0.1:{port}/"
    finally:
        server.should_exit = True
        thread.join(5)
        sock.close()


class Client:
    """JSON over HTTP with its own cookie jar: one participant's browser."""

    def __init__(self, base: str) -> None:
        self.base = base
        self.opener = urllib.request.build_opener(urllib.request.HTTPCookieProcessor(http.cookiejar.CookieJar()))

    def request(
        self, method: str, path: str, body: Any = None, raw: bytes | None = None, headers: dict[str, str] | None = None
    ) -> tuple[int, Any]:
        data = raw if raw is not None else (json.dumps(body).encode() if body is not None else None)
        request = urllib.request.Request(
            self.base + path.lstrip("/"), data=data, method=method, headers={"Content-Type": "application/json", **(headers or {})}
        )
        try:
            with self.opener.open(request, timeout=60) as response:
                return response.status, _decode(response.read(), response.headers.get("content-type", ""))
        except urllib.error.HTTPError as error:
            return error.code, _decode(error.read(), error.headers.get("content-type", ""))

    def get(self, path: str, **kwargs: Any) -> tuple[int, Any]:
        return self.request("GET", path, **kwargs)

    def post(self, path: str, body: Any = None, **kwargs: Any) -> tuple[int, Any]:
        return self.request("POST", path, body, **kwargs)


def answer_all(client: Client, state: dict[str, Any], value: int = 5) -> dict[str, Any]:
    """Answer the current questionnaire (every item) and move on."""
    questionnaire = state["questionnaire"]
    for item in questionnaire["items"]:
        answer = {"likert": value, "number": 30, "choice": (item["options"] or ["x"])[0], "text": "fine"}[item["type"]]
        status, body = client.post("/api/study/answer", {"step": state["step"], "item": item["id"], "value": answer})
        assert status == 200, body
    status, state = client.post("/api/study/next", {"step": state["step"]})
    assert status == 200, state
    return state


def complete_session(client: Client, code: str, value: int = 5) -> dict[str, Any]:
    """Enrol as `code` and go through every screen, every Likert answer `value`."""
    status, state = client.post("/api/study/enter", {"code": code})
    assert status == 200, state
    while state["current"]["kind"] != "done":
        kind = state["current"]["kind"]
        if kind == "questionnaire":
            state = answer_all(client, state, value)
            continue
        if kind == "task":
            status, events = client.post("/api/study/train", {"drawing": PAPER_DRAWING})
            assert status == 200 and events[-1]["type"] == "done", events[-1]
        status, state = client.post("/api/study/next", {"step": state["step"]})
        assert status == 200, state
    return state


def _decode(data: bytes, kind: str) -> Any:
    if "ndjson" in kind:
        return [json.loads(line) for line in data.decode().splitlines() if line.strip()]
    if "json" in kind:
        return json.loads(data)
    return data.decode()


class StudioProcess:
    """`shieldlang studio ...` as a researcher starts it; `kill()` is SIGKILL (a crash)."""

    def __init__(self, *args: str, cwd: Path | None = None) -> None:
        self.args = args
        self.cwd = cwd
        self.process: subprocess.Popen[str] | None = None
        self.lines: list[str] = []
        self.url = ""

    def start(self) -> StudioProcess:
        env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""), PYTHONUNBUFFERED="1")
        self.process = subprocess.Popen(
            [*shieldlang_command(), "studio", *self.args],
            cwd=self.cwd or ROOT,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        assert self.process.stdout is not None
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            line = self.process.stdout.readline()
            if not line:
                break
            self.lines.append(line.rstrip("\n"))
            if "http://" in line and not self.url:
                self.url = line[line.index("http://") :].split()[0]
            if line.startswith("admin token:") or ("studio at" in line):
                threading.Thread(target=self._drain, daemon=True).start()
                return self
        raise AssertionError("the studio did not start:\n" + "\n".join(self.lines))

    def _drain(self) -> None:
        assert self.process is not None and self.process.stdout is not None
        for line in self.process.stdout:
            self.lines.append(line.rstrip("\n"))

    @property
    def port(self) -> int:
        return int(self.url.rstrip("/").rsplit(":", 1)[1])

    def kill(self) -> None:
        if self.process is not None and self.process.poll() is None:
            self.process.send_signal(signal.SIGKILL)
            self.process.wait(10)

    def stop(self) -> None:
        if self.process is not None and self.process.poll() is None:
            self.process.send_signal(signal.SIGINT)
            try:
                self.process.wait(10)
            except subprocess.TimeoutExpired:
                self.kill()


def python() -> str:
    return sys.executable
