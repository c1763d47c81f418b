"""The studio's web server: a Starlette app serving plain files and a small JSON API.

    app = create_app()                                   # the free studio
    app = create_app(study, Store("study.db"), token)    # study mode

Every request body is JSON of at most MAX_BODY bytes; every refusal is JSON
`{"error": ..., "hint": ..., "where": ...}` with a 4xx status, never a traceback. Training
answers in NDJSON, one event a line, as it happens (`training.stream_training`).

In study mode the participant's session is a cookie; the server, not the page, decides which
condition a participant trains under and which questionnaire an answer belongs to (the current
step of their session), so a page cannot write into another step or read another session.
"""

from __future__ import annotations

import json
import secrets
from collections.abc import Awaitable, Callable, Iterator
from pathlib import Path
from typing import Any

from starlette.applications import Starlette
from starlette.middleware import Middleware
from starlette.middleware.trustedhost import TrustedHostMiddleware
from starlette.requests import Request
from starlette.responses import FileResponse, JSONResponse, PlainTextResponse, Response, StreamingResponse
from starlette.routing import BaseRoute, Mount, Route
from starlette.staticfiles import StaticFiles

from shieldlang.errors import DataError, ShieldlangError, SpecError
from shieldlang.studio import grids, training
from shieldlang.studio.store import Participant, Store
from shieldlang.studio.study import CODE, Study

STATIC = Path(__file__).resolve().parent / "static"
#: The largest request body accepted (bytes): a 20 x 20 drawing or a spec text is far smaller.
MAX_BODY = 64 * 1024
COOKIE = "shieldlang_session"

Handler = Callable[[Request], Awaitable[Response]]


class _Refused(Exception):
    def __init__(self, status: int, message: str, hint: str | None = None, where: str | None = None) -> None:
        super().__init__(message)
        self.status, self.message, self.hint, self.where = status, message, hint, where


def _error(status: int, message: str, hint: str | None = None, where: str | None = None) -> JSONResponse:
    return JSONResponse({"error": message, "hint": hint, "where": where}, status_code=status)


def _api(handler: Handler) -> Handler:
    """Every refusal as a JSON error: our own errors are 400, a bad spec 422."""

    async def wrapped(request: Request) -> Response:
        try:
            return await handler(request)
        except _Refused as refused:
            return _error(refused.status, refused.message, refused.hint, refused.where)
        except SpecError as error:
            return JSONResponse({"error": error.message, "hint": error.hint, "diagnostics": grids.diagnostics_json(error)}, status_code=422)
        except DataError as error:
            return _error(400, error.message, error.hint, error.where)
        except ShieldlangError as error:
            return _error(400, str(error))

    return wrapped


async def _json_body(request: Request) -> dict[str, Any]:
    """The request's JSON object, refusing oversized, non-JSON and non-object bodies. The
    content type must say JSON: a plain HTML form on another site cannot send one, so no other
    page in the browser can post to the studio behind its user's back."""
    if request.headers.get("content-type", "").split(";")[0].strip().lower() != "application/json":
        raise _Refused(415, "the request must be JSON (Content-Type: application/json)", "send the body as JSON")
    declared = request.headers.get("content-length")
    if declared is not None and (not declared.isdigit() or int(declared) > MAX_BODY):
        raise _Refused(413, f"the request is larger than {MAX_BODY // 1024} KB", "send a smaller drawing or spec")
    body = b""
    async for chunk in request.stream():
        body += chunk
        if len(body) > MAX_BODY:
            raise _Refused(413, f"the request is larger than {MAX_BODY // 1024} KB", "send a smaller drawing or spec")
    try:
        data = json.loads(body or b"{}")
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise _Refused(400, f"the request is not valid JSON: {error}", "send a JSON object") from None
    if not isinstance(data, dict):
        raise _Refused(400, "the request must be a JSON object", '{"source": "..."}')
    return data


def _source(data: dict[str, Any]) -> str:
    source = data.get("source")
    if not isinstance(source, str):
        raise _Refused(400, "`source` must be the spec text", where="spec")
    return source


def _ndjson(events: Iterator[dict[str, Any]]) -> StreamingResponse:
    def lines() -> Iterator[bytes]:
        for event in events:
            yield (json.dumps(event) + "\n").encode("utf-8")

    return StreamingResponse(lines(), media_type="application/x-ndjson", headers={"Cache-Control": "no-store", "X-Accel-Buffering": "no"})


def _build(data: dict[str, Any]) -> dict[str, Any]:
    """A drawing as checked spec text, with the preference's own error apart."""
    drawing = grids.drawing_from_json(data.get("drawing"))
    preference_error = None
    rule = None
    try:
        rule = grids.preference_rule_text(drawing.preference) if drawing.preference else None
    except SpecError as error:
        preference_error = grids.diagnostics_json(error)[0]
    source = grids.spec_source(drawing, rule)
    spec, diagnostics = grids.check_source(source)
    view = grids.grid_view(spec) if spec is not None else None
    return {"source": source, "diagnostics": diagnostics, "preference_error": preference_error, "rule": rule, "view": view}


def _check(source: str) -> dict[str, Any]:
    spec, diagnostics = grids.check_source(source)
    view = None
    if spec is not None:
        try:
            view = grids.grid_view(spec)
        except DataError as error:
            diagnostics = [
                {
                    "line": 1,
                    "column": 1,
                    "width": 1,
                    "message": error.message,
                    "hint": error.hint,
                    "severity": "error",
                    "code": "studio",
                    "text": str(error),
                }
            ]
    return {"ok": not diagnostics, "diagnostics": diagnostics, "view": view, "name": getattr(spec, "name", None)}


#: The names the page may be reached by when the server listens on this machine only. Any other
#: Host header is refused, so a web page whose name resolves to 127.0.0.1 (DNS rebinding) cannot
#: talk to the studio from the browser.
LOCAL_HOSTS = ("127.0.0.1", "localhost", "[::1]")


def create_app(
    study: Study | None = None, store: Store | None = None, admin_token: str | None = None, allowed_hosts: tuple[str, ...] = LOCAL_HOSTS
) -> Starlette:
    """The studio app: free mode without `study`, study mode (with `store`) with it.
    `allowed_hosts`: the Host names it answers (`("*",)`: any, for `--host` beyond this machine)."""
    if study is not None and (store is None or not admin_token):
        raise ValueError("study mode needs a store and an admin token")

    async def config(request: Request) -> Response:
        return JSONResponse(
            {
                "mode": "study" if study else "free",
                "preferences": [
                    {"key": k, "sentence": v} for k, v in grids.PAPER_PREFERENCES.items() if study is None or k in study.preferences
                ],
                "free_text": True if study is None else study.free_text,
                "conditions": [{"name": c.name, "description": c.description} for c in _conditions()],
                "max_side": grids.MAX_SIDE,
                "max_episodes": training.MAX_EPISODES,
                "title": study.title if study else "shieldlang studio",
                "overlay": True if study is None else study.overlay,
            }
        )

    async def build(request: Request) -> Response:
        return JSONResponse(_build(await _json_body(request)))

    async def check(request: Request) -> Response:
        return JSONResponse(_check(_source(await _json_body(request))))

    async def train(request: Request) -> Response:
        if study is not None:
            raise _Refused(403, "in a study, training runs through the session", "use the study page")
        data = await _json_body(request)
        spec, diagnostics = grids.check_source(_source(data))
        if spec is None:
            raise _Refused(422, "the spec has errors: fix them first", diagnostics[0]["text"], "spec")
        grids.grid_view(spec)  # refuses worlds the page cannot draw, and oversized grids
        return _ndjson(training.stream_training(training.request_from_json(spec, data)))

    routes: list[BaseRoute] = [
        Route("/api/config", _api(config)),
        Route("/api/build", _api(build), methods=["POST"]),
        Route("/api/check", _api(check), methods=["POST"]),
        Route("/api/train", _api(train), methods=["POST"]),
    ]
    if study is None:
        routes.append(Route("/", lambda request: FileResponse(STATIC / "studio.html")))
    else:
        assert store is not None and admin_token is not None
        routes += _study_routes(study, store, admin_token)
    routes.append(Mount("/static", StaticFiles(directory=STATIC), name="static"))
    app = Starlette(routes=routes, middleware=[Middleware(TrustedHostMiddleware, allowed_hosts=list(allowed_hosts))])
    app.state.study, app.state.store = study, store
    return app


def _conditions() -> list[Any]:
    from shieldlang.runtime.conditions import CONDITIONS

    return list(CONDITIONS.values())


def _study_routes(study: Study, store: Store, admin_token: str) -> list[BaseRoute]:
    def session(request: Request) -> tuple[Participant, Any]:
        participant = store.participant_by_token(request.cookies.get(COOKIE))
        if participant is None:
            raise _Refused(401, "no session: enter your participant code", where="session")
        steps = study.steps(list(participant.conditions))
        return participant, steps[min(participant.step, len(steps) - 1)]

    def state_of(participant: Participant) -> dict[str, Any]:
        steps = study.steps(list(participant.conditions))
        index = min(participant.step, len(steps) - 1)
        step = steps[index]
        out: dict[str, Any] = {
            "code": participant.code,
            "resume_key": participant.resume_key,
            "step": index,
            "steps": len(steps),
            "current": step.to_json(),
            "position": participant.conditions.index(step.condition) + 1 if step.condition else None,
            "conditions": len(participant.conditions),
        }
        if step.kind == "intro":
            out["intro"] = study.intro.strip()
        if step.kind == "questionnaire":
            assert step.questionnaire is not None
            out["questionnaire"] = study.questionnaire(step.questionnaire).to_json()
            out["answers"] = store.answers(participant.code, step.questionnaire, step.condition)
        if step.kind == "task":
            run = store.last_run(participant.code, step.condition)
            # What the page shows again: this condition's map after a reload, or (a map drawn
            # once) the first map.
            previous = run or (store.last_run(participant.code) if study.map.policy == "participant-once" else None)
            out["task"] = {
                "rows": study.map.rows,
                "cols": study.map.cols,
                "start": list(study.map.start),
                "policy": study.map.policy,
                "episodes": study.episodes,
                "trained": run is not None,
                "drawing": previous["drawing"] if previous else None,
            }
            if study.map.policy == "fixed":
                out["task"]["view"] = _check(_fixed_source(study))["view"]
        return out

    def cookie(response: Response, token: str) -> Response:
        response.set_cookie(COOKIE, token, max_age=60 * 60 * 24 * 30, httponly=True, samesite="strict")
        return response

    async def page(request: Request) -> Response:
        return FileResponse(STATIC / "study.html")

    async def admin_page(request: Request) -> Response:
        return FileResponse(STATIC / "admin.html")

    async def enter(request: Request) -> Response:
        data = await _json_body(request)
        code = data.get("code")
        if not isinstance(code, str) or not CODE.match(code.strip()):
            raise _Refused(400, "a participant code is 1 to 32 letters, digits, - or _", "use the code the researcher gave you", "code")
        code = code.strip()
        if study.codes and code not in study.codes:
            raise _Refused(403, f"the code {code} is not one of this study's codes", "check the code the researcher gave you", "code")
        resume_key = data.get("resume_key")
        if isinstance(resume_key, str) and resume_key.strip():
            participant, token = store.resume(code, resume_key)
        else:
            participant, token = store.enroll(code, study.order)
        return cookie(JSONResponse(state_of(participant)), token)

    async def state(request: Request) -> Response:
        participant, _ = session(request)
        return JSONResponse(state_of(participant))

    async def answer(request: Request) -> Response:
        participant, step = session(request)
        data = await _json_body(request)
        if step.kind != "questionnaire" or step.questionnaire is None:
            raise _Refused(409, "this screen has no questions", "reload the page", "answer")
        if data.get("step") != participant.step:
            raise _Refused(
                409, "this answer belongs to another screen of your session", "reload the page to continue where you are", "answer"
            )
        questionnaire = study.questionnaire(step.questionnaire)
        item_id = data.get("item")
        if not isinstance(item_id, str):
            raise _Refused(400, "`item` must name a question", where="answer")
        item = questionnaire.item(item_id)
        value = item.check(data.get("value"))
        store.answer(participant.code, questionnaire.id, step.condition, item.id, item.factor or item.id, value)
        return JSONResponse({"stored": True, "item": item.id, "value": value})

    async def next_step(request: Request) -> Response:
        participant, step = session(request)
        data = await _json_body(request)
        if data.get("step") != participant.step:
            return JSONResponse(state_of(participant))  # a second click on the same button: already moved on
        if step.kind == "done":
            raise _Refused(409, "the session is complete", "thank you!", "session")
        if step.kind == "questionnaire" and step.questionnaire is not None:
            questionnaire = study.questionnaire(step.questionnaire)
            given = store.answers(participant.code, questionnaire.id, step.condition)
            missing = [item.text or item.id for item in questionnaire.items if item.required and item.id not in given]
            if missing:
                raise _Refused(
                    409,
                    f"{len(missing)} question{'s' if len(missing) != 1 else ''} still unanswered",
                    "first unanswered: " + missing[0],
                    "answer",
                )
        if step.kind == "task" and store.last_run(participant.code, step.condition) is None:
            raise _Refused(409, "the robot has not learned yet", "press Train and watch it learn first", "task")
        steps = study.steps(list(participant.conditions))
        store.advance(participant.code, participant.step, finished=participant.step + 1 == len(steps) - 1)
        updated = store.participant_by_token(request.cookies.get(COOKIE))
        assert updated is not None
        return JSONResponse(state_of(updated))

    async def study_train(request: Request) -> Response:
        participant, step = session(request)
        data = await _json_body(request)
        if step.kind != "task" or step.condition is None:
            raise _Refused(409, "this screen has no training", "reload the page", "task")
        if study.map.policy == "fixed":
            source, drawing_json = _fixed_source(study), {}
        else:
            previous = store.last_run(participant.code) if study.map.policy == "participant-once" else None
            raw = previous["drawing"] if previous else data.get("drawing")
            if isinstance(raw, dict):
                raw = {**raw, "rows": study.map.rows, "cols": study.map.cols, "start": list(study.map.start)}
            drawing = grids.drawing_from_json(raw)
            if drawing.preference not in study.preferences and not study.free_text:
                raise _Refused(400, "choose one of the offered preferences", ", ".join(study.preferences), "preference")
            source = grids.spec_source(drawing, grids.preference_rule_text(drawing.preference))
            drawing_json = drawing.to_json()
        spec, diagnostics = grids.check_source(source)
        if spec is None:
            raise _Refused(422, "the map has errors", diagnostics[0]["text"], "spec")
        position = participant.conditions.index(step.condition)
        request_ = training.TrainingRequest(spec, step.condition, study.episodes, participant.position * 100 + position, study.agent)

        def events() -> Iterator[dict[str, Any]]:
            for event in training.stream_training(request_):
                if event["type"] == "done":
                    store.save_run(participant.code, step.condition or "", drawing_json, source, event["summary"])
                    event = {"type": "done", "summary": {"episodes": event["summary"]["episodes"]}}
                yield event

        return _ndjson(events())

    def admin(handler: Handler) -> Handler:
        async def guarded(request: Request) -> Response:
            given = request.headers.get("authorization", "").removeprefix("Bearer ").strip() or request.query_params.get("token", "")
            if not secrets.compare_digest(given.encode(), admin_token.encode()):
                raise _Refused(403, "the admin token is missing or wrong", "use the token printed when the server started", "admin")
            return await handler(request)

        return guarded

    async def progress(request: Request) -> Response:
        counts = store.answer_counts()
        people = []
        for p in store.participants():
            steps = study.steps(list(p.conditions))
            step = steps[min(p.step, len(steps) - 1)]
            people.append(
                {
                    "code": p.code,
                    "position": p.position,
                    "order": list(p.conditions),
                    "step": p.step,
                    "steps": len(steps),
                    "at": step.to_json(),
                    "answers": counts.get(p.code, 0),
                    "resume_key": p.resume_key,
                    "created": p.created,
                    "updated": p.updated,
                    "finished": p.finished,
                }
            )
        return JSONResponse({"title": study.title, "participants": people, "answers": sum(counts.values())})

    async def export(request: Request) -> Response:
        return PlainTextResponse(
            store.export_csv(),
            media_type="text/csv; charset=utf-8",
            headers={"Content-Disposition": 'attachment; filename="study-answers.csv"'},
        )

    return [
        Route("/", page),
        Route("/admin", admin_page),
        Route("/api/study/enter", _api(enter), methods=["POST"]),
        Route("/api/study/state", _api(state)),
        Route("/api/study/answer", _api(answer), methods=["POST"]),
        Route("/api/study/next", _api(next_step), methods=["POST"]),
        Route("/api/study/train", _api(study_train), methods=["POST"]),
        Route("/api/admin/progress", _api(admin(progress))),
        Route("/api/admin/export.csv", _api(admin(export))),
    ]


def _fixed_source(study: Study) -> str:
    from shieldlang.lang.loading import read_spec_text

    assert study.map.spec is not None
    return read_spec_text(study.map.spec)


def serve(app: Starlette, host: str = "127.0.0.1", port: int = 0, on_ready: Callable[[str], None] | None = None) -> None:
    """Run `app` with uvicorn on `host:port` (port 0: a free one); `on_ready(url)` once bound."""
    import socket

    import uvicorn

    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((host, port))
        sock.listen(128)  # before the address is printed: a browser may connect at once, and waits in the backlog
    except OSError as error:
        sock.close()
        raise DataError(
            f"cannot listen on {host}:{port}: {error.strerror or error}", hint="choose another --port, or leave it out for a free one"
        ) from None
    bound = sock.getsockname()[1]
    shown = f"[{host}]" if ":" in host else host
    config = uvicorn.Config(app, log_level="warning", access_log=False, timeout_graceful_shutdown=1)
    server = uvicorn.Server(config)
    if on_ready is not None:
        on_ready(f"http://{shown}:{bound}/")
    server.run(sockets=[sock])
