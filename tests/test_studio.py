"""The studio's parts and its HTTP API, against a real uvicorn server on 127.0.0.1: the drawing
as a spec, counterbalancing, the study file, the SQLite store, training as `shieldlang run`
trains, study sessions, privacy, and every refusal as a clear JSON error."""

from __future__ import annotations

import json
import sqlite3
import threading
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from shieldlang.errors import DataError
from shieldlang.lang.loading import load
from shieldlang.studio import grids
from shieldlang.studio.latin import balanced_latin_square, condition_order
from shieldlang.studio.server import MAX_BODY, create_app
from shieldlang.studio.store import CSV_COLUMNS, Store
from shieldlang.studio.study import load_study, parse_study
from tests.conftest import ROOT, assert_no_traceback, run_shieldlang
from tests.strategies import drawings
from tests.studio_helpers import PAPER_DRAWING, Client, complete_session, quick_study, served

# -- the drawing as a spec ------------------------------------------------------------------------


def test_the_papers_drawing_is_the_papers_spec() -> None:
    drawing = grids.drawing_from_json(PAPER_DRAWING)
    spec, diagnostics = grids.check_source(grids.spec_source(drawing, grids.preference_rule_text("clockwise")))
    assert diagnostics == []
    paper = load(ROOT / "specs" / "paper_clockwise.shield")
    assert np.array_equal(spec.world.obstacles, paper.world.obstacles)
    assert np.array_equal(spec.world.goals, paper.world.goals)
    assert spec.world.start == paper.world.start
    assert spec.preference_rules == paper.preference_rules


@given(drawings())
def test_every_drawing_checks_and_draws_back_the_same(data: dict[str, object]) -> None:
    drawing = grids.drawing_from_json(data)
    spec, diagnostics = grids.check_source(grids.spec_source(drawing, grids.preference_rule_text(drawing.preference)))
    assert diagnostics == [], diagnostics
    view = grids.grid_view(spec)
    assert (view["rows"], view["cols"]) == (drawing.rows, drawing.cols)
    assert tuple(view["start"]) == drawing.start and tuple(view["goal"]) == drawing.goal
    assert {tuple(c) for c in view["obstacles"]} == set(drawing.obstacles)
    # The overlay: never a safe move into an obstacle or off the grid (brute force over cells).
    steps = [(-1, 0), (0, 1), (1, 0), (0, -1)]
    for state, moves in enumerate(view["safe"]):
        r, c = divmod(state, drawing.cols)
        if (r, c) in drawing.obstacles or (r, c) == drawing.goal:  # the episode ends at the goal
            continue
        for action, ok in enumerate(moves):
            nr, nc = r + steps[action][0], c + steps[action][1]
            if ok:
                assert 0 <= nr < drawing.rows and 0 <= nc < drawing.cols and (nr, nc) not in drawing.obstacles


@pytest.mark.parametrize(
    "change, message",
    [
        ({"rows": 21}, "a 21 x 6 grid is not allowed"),
        ({"cols": 1}, "a 5 x 1 grid is not allowed"),
        ({"rows": "5"}, "`rows` must be a whole number, not str"),
        ({"goal": [4, 0]}, "the start and the goal are the same cell"),
        ({"goal": [9, 9]}, "`goal` (9, 9) is outside the 5 x 6 grid"),
        ({"start": "A1"}, "`start` must be a cell [row, col]"),
        ({"obstacles": {"a": 1}}, "`obstacles` must be a list of cells [row, col]"),
        ({"preference": "x" * 201}, "`preference` must be a sentence of at most 200 characters"),
    ],
)
def test_a_bad_drawing_is_refused_with_a_clear_message(change: dict[str, object], message: str) -> None:
    with pytest.raises(DataError) as caught:
        grids.drawing_from_json({**PAPER_DRAWING, **change})
    assert caught.value.message == message


def test_an_unknown_preference_sentence_is_a_positioned_error() -> None:
    from shieldlang.errors import SpecError

    with pytest.raises(SpecError) as caught:
        grids.preference_rule_text("fly to the moon")
    assert "no preference of the language matches 'fly to the moon'" in caught.value.message
    assert caught.value.hint and "head north" in caught.value.hint


# -- counterbalancing ------------------------------------------------------------------------------


@pytest.mark.parametrize("n", range(1, 9))
def test_the_latin_square_is_balanced(n: int) -> None:
    rows = balanced_latin_square(n)
    assert len(rows) == (2 * n if n % 2 and n > 1 else n)
    for row in rows:
        assert sorted(row) == list(range(n))
    for position in range(n):  # every condition equally often in every position
        assert set(Counter(row[position] for row in rows).values()) == {len(rows) // n}
    if n > 1:  # every condition right after every other one equally often
        pairs = Counter((row[i], row[i + 1]) for row in rows for i in range(n - 1))
        assert len(pairs) == n * (n - 1) and len(set(pairs.values())) == 1


@given(st.integers(0, 200))
def test_participants_cycle_through_the_rows(index: int) -> None:
    conditions = ["L1", "L2", "L3", "L4"]
    order = condition_order(conditions, "balanced-latin-square", index)
    assert order == condition_order(conditions, "balanced-latin-square", index + 4)
    assert sorted(order) == conditions
    assert sorted(condition_order(conditions, "random", index)) == conditions


# -- the study file --------------------------------------------------------------------------------


def test_the_papers_study_file() -> None:
    study = load_study("paper")
    assert study.conditions == ("L1", "L2", "L3", "L4")
    factors = study.factor_items()
    assert [len(factors[f]) for f in ("Sociability", "Animacy", "Agency", "Disturbance")] == [4, 4, 4, 4]
    assert {f for f in factors} >= {"Legibility", "Predictability", "Expectability", "Safety", "Comfort", "Reliability"}
    assert study.dropped() == ["uncanny", "weird"]
    assert all(
        item.points == 7 and item.low == "Not at all" and item.high == "Totally"
        for q in study.questionnaires
        for item in q.items
        if item.type == "likert"
    )
    steps = study.steps(study.order(0))
    assert [s.kind for s in steps].count("task") == 4 and len(steps) == 1 + 2 + 4 * 4 + 1


@pytest.mark.parametrize(
    "text, message, hint",
    [
        ('conditons = ["L1"]', "unknown key `conditons`", "did you mean `conditions`?"),
        ('conditions = ["L5"]', "unknown condition 'L5'", None),
        ("episodes = 0", "`episodes` must be a whole number from 1 to 2000, not 0", None),
        ('counterbalance = "latin"', "`counterbalance` 'latin' is not one of balanced-latin-square, random, fixed", None),
        ("[map]\nrows = 30", "`map.rows` must be a whole number from 2 to 20, not 30", None),
        ('[[questionnaire]]\nid = "q"\nitems = [{ id = "a", type = "choice" }]', 'a `type = "choice"` item needs `options`', None),
        ('[[questionnaire]]\nid = "q"\ndrop = ["b"]\nitems = [{ id = "a" }]', "`drop` names 'b', which is no item here", None),
        (
            '[[questionnaire]]\nid = "q"\nitems = [{ id = "a", type = "likret" }]',
            "`type` 'likret' is not one of likert, number, choice, text",
            "did you mean `likert`?",
        ),
        ("title = ", "not a valid TOML file", None),
    ],
)
def test_a_bad_study_file_names_the_key(text: str, message: str, hint: str | None) -> None:
    with pytest.raises(DataError) as caught:
        parse_study(text, "my.toml")
    assert message in caught.value.message
    assert caught.value.where and caught.value.where.startswith("my.toml")
    if hint:
        assert caught.value.hint == hint


# -- the store -------------------------------------------------------------------------------------


def test_the_store_is_wal_and_enrols_concurrently_without_sharing_a_row(tmp_path: Path) -> None:
    study = load_study("paper")
    store = Store(tmp_path / "s.db", study.source)
    tokens: list[str] = []

    def enrol(index: int) -> None:
        _, token = store.enroll(f"P{index}", study.order)
        tokens.append(token)

    threads = [threading.Thread(target=enrol, args=(i,)) for i in range(12)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    people = store.participants()
    assert sorted(p.position for p in people) == list(range(12))
    for p in people:
        assert list(p.conditions) == study.order(p.position)
    with sqlite3.connect(tmp_path / "s.db") as db:
        assert db.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
        # Only hashes of the session tokens are stored.
        stored = {row[0] for row in db.execute("SELECT token_sha256 FROM participants")}
    assert not stored & set(tokens)
    with pytest.raises(DataError, match="already in use"):
        store.enroll("P3", study.order)
    with pytest.raises(DataError, match="belongs to a different study file"):
        Store(tmp_path / "s.db", study.source + "\n# changed\n")


def test_an_answer_is_committed_before_the_call_returns(tmp_path: Path) -> None:
    store = Store(tmp_path / "s.db", "study")
    participant, _ = store.enroll("A", lambda position: ["L1", "L2"])
    store.answer("A", "transparency", "L1", "legibility", "Legibility", "5")
    # A second connection (another process would be the same) sees it at once.
    with sqlite3.connect(tmp_path / "s.db") as db:
        assert db.execute("SELECT value FROM answers").fetchall() == [("5",)]
    store.answer("A", "transparency", "L1", "legibility", "Legibility", "6")  # changing one's mind replaces it
    assert store.answers("A", "transparency", "L1") == {"legibility": "6"}
    header, row = store.export_csv().splitlines()
    assert header.split(",") == list(CSV_COLUMNS)
    assert row.startswith("A,1,L1,transparency,Legibility,legibility,6,")


# -- the HTTP API, free mode -----------------------------------------------------------------------


@pytest.fixture(scope="module")
def studio() -> object:
    with served(create_app()) as base:
        yield base


def test_the_page_and_its_files_are_served(studio: str) -> None:
    client = Client(studio)
    status, page = client.get("/")
    assert status == 200 and '<script type="module" src="/static/studio.js">' in page
    for name in ("studio.js", "board.js", "style.css"):
        assert client.get(f"/static/{name}")[0] == 200
    assert client.get("/static/../server.py")[0] == 404


def test_build_and_check(studio: str) -> None:
    client = Client(studio)
    status, built = client.post("/api/build", {"drawing": PAPER_DRAWING})
    assert status == 200 and built["diagnostics"] == [] and built["rule"] == "prefer avoiding obstacles clockwise"
    assert built["view"]["preferred"][7] == 0  # at (1, 1), beside the wall: up (clockwise)
    status, bad = client.post("/api/build", {"drawing": {**PAPER_DRAWING, "preference": "dance"}})
    assert status == 200 and bad["preference_error"]["message"] == "no preference of the language matches 'dance'"
    broken = built["source"].replace("never enter obstacle", "never entr obstacle")
    status, checked = client.post("/api/check", {"source": broken})
    assert status == 200 and not checked["ok"]
    first = checked["diagnostics"][0]
    assert (first["line"], first["column"]) == (broken.splitlines().index("  never entr obstacle") + 1, 9)
    assert "did you mean `enter`?" in first["hint"]


@pytest.mark.parametrize(
    "path, raw, status, message",
    [
        ("/api/build", b"{not json", 400, "the request is not valid JSON"),
        ("/api/build", b"[1, 2]", 400, "the request must be a JSON object"),
        ("/api/build", b'{"drawing": {"rows": 500, "cols": 500}}', 400, "a 500 x 500 grid is not allowed"),
        ("/api/check", b'{"source": 3}', 400, "`source` must be the spec text"),
        ("/api/check", json.dumps({"source": "x" * 30_000}).encode(), 400, "the spec text is 30000 characters long"),
        ("/api/build", b'{"pad": "' + b"x" * MAX_BODY + b'"}', 413, "the request is larger than 64 KB"),
        ("/api/train", json.dumps({"source": "nonsense"}).encode(), 422, "the spec has errors: fix them first"),
        (
            "/api/train",
            json.dumps({"source": (ROOT / "specs/frozenlake_4x4.shield").read_text()}).encode(),
            400,
            "the studio draws grid worlds only",
        ),
        (
            "/api/train",
            json.dumps({"source": (ROOT / "specs/paper_north.shield").read_text(), "episodes": 5000}).encode(),
            400,
            "5000 episodes is too many",
        ),
        (
            "/api/train",
            json.dumps({"source": (ROOT / "specs/paper_north.shield").read_text(), "condition": "L9"}).encode(),
            400,
            "unknown condition 'L9'",
        ),
    ],
)
def test_malformed_and_oversized_requests_are_refused_clearly(studio: str, path: str, raw: bytes, status: int, message: str) -> None:
    got, body = Client(studio).post(path, raw=raw)
    assert got == status
    assert message in body["error"], body
    assert "Traceback" not in json.dumps(body)


def test_other_sites_cannot_use_the_studio(studio: str) -> None:
    client = Client(studio)
    # A cross-site HTML form can only send form or text bodies: refused.
    status, body = client.post("/api/build", raw=json.dumps({"drawing": PAPER_DRAWING}).encode(), headers={"Content-Type": "text/plain"})
    assert status == 415 and body["error"] == "the request must be JSON (Content-Type: application/json)"
    # A page under another name that resolves to 127.0.0.1 (DNS rebinding): refused.
    status, _ = client.get("/api/config", headers={"Host": "evil.example:80"})
    assert status == 400
    assert client.get("/api/config", headers={"Host": "localhost"})[0] == 200


def test_training_streams_what_run_computes(studio: str, tmp_path: Path) -> None:
    source = (ROOT / "specs" / "paper_clockwise.shield").read_text()
    status, events = Client(studio).post("/api/train", {"source": source, "condition": "L3", "episodes": 40, "seed": 3})
    assert status == 200
    kinds = [e["type"] for e in events]
    assert kinds == ["start"] + ["episode"] * 40 + ["final", "done"]
    (tmp_path / "spec.shield").write_text(source)
    result = run_shieldlang(
        "run",
        str(tmp_path / "spec.shield"),
        "--condition",
        "L3",
        "--episodes",
        "40",
        "--seed",
        "3",
        "--quiet",
        "--summary-json",
        str(tmp_path / "s.json"),
    )
    assert_no_traceback(result)
    assert result.returncode == 0, result.stderr
    assert events[-1]["summary"] == json.loads((tmp_path / "s.json").read_text())
    # Each explanation sits at the step it explains: the move from path[k] to path[k + 1]
    # goes the way the sentence says it went.
    moves = {"up": (-1, 0), "right": (0, 1), "down": (1, 0), "left": (0, -1)}
    checked = 0
    for event in events[1:-1]:
        assert len(event["path"]) == event["steps"] + 1
        for said in event["explanations"]:
            if not said["text"].startswith("I went "):
                continue
            went = said["text"].split()[2]
            here, there = divmod(event["path"][said["step"]], 6), divmod(event["path"][said["step"] + 1], 6)
            assert (there[0] - here[0], there[1] - here[1]) == moves[went], said
            checked += 1
    assert checked > 10


def test_conditions_without_explanations_stream_none(studio: str) -> None:
    source = (ROOT / "specs" / "paper_clockwise.shield").read_text()
    _, events = Client(studio).post("/api/train", {"source": source, "condition": "L1", "episodes": 20})
    assert all(e["explanations"] == [] for e in events if e["type"] in ("episode", "final"))
    assert events[-1]["summary"]["overrides"]["total"] > 0  # the shield still acted


# -- study mode ------------------------------------------------------------------------------------


@pytest.fixture
def study_server(tmp_path: Path) -> object:
    study = load_study(str(quick_study(tmp_path, episodes=4)))
    store = Store(tmp_path / "study.db", study.source)
    with served(create_app(study, store, "admin-secret")) as base:
        yield base, store, study


def test_a_whole_session_is_stored_and_exported(study_server: tuple[str, Store, object]) -> None:
    base, store, study = study_server
    client = Client(base)
    complete_session(client, "P01")
    participant = store.participants()[0]
    assert participant.finished is not None
    expected = sum(len(q.items) * (len(study.conditions) if q.when == "after-each" else 1) for q in study.questionnaires)  # type: ignore[attr-defined]
    assert store.count_answers() == expected
    status, _ = Client(base).get("/api/admin/export.csv")
    assert status == 403
    status, csv_text = Client(base).get("/api/admin/export.csv", headers={"Authorization": "Bearer admin-secret"})
    assert status == 200 and len(csv_text.splitlines()) == expected + 1
    status, progress = Client(base).get("/api/admin/progress?token=admin-secret")
    assert progress["participants"][0]["finished"] and progress["answers"] == expected
    runs = [store.last_run("P01", c) for c in participant.conditions]
    assert all(r is not None and r["summary"]["episodes"] == 4 for r in runs)


def test_the_session_refuses_what_does_not_belong_to_its_step(study_server: tuple[str, Store, object]) -> None:
    base, _, _ = study_server
    client = Client(base)
    assert client.get("/api/study/state")[0] == 401
    assert client.post("/api/study/enter", {"code": "no spaces please"})[0] == 400
    status, state = client.post("/api/study/enter", {"code": "P02"})
    assert state["current"]["kind"] == "intro"
    status, body = client.post("/api/study/answer", {"step": 0, "item": "age", "value": 3})
    assert status == 409 and body["error"] == "this screen has no questions"
    status, state = client.post("/api/study/next", {"step": 0})
    status, body = client.post("/api/study/next", {"step": 0})  # a double click moves on once
    assert status == 200 and body["step"] == 1
    status, body = client.post("/api/study/answer", {"step": 1, "item": "gender", "value": "robot"})
    assert status == 400 and body["error"] == "the answer must be one of the options, not 'robot'"
    status, body = client.post("/api/study/answer", {"step": 1, "item": "agee", "value": 3})
    assert status == 400 and body["hint"] == "did you mean `age`?"
    status, body = client.post("/api/study/answer", {"step": 7, "item": "age", "value": 30})
    assert status == 409
    status, body = client.post("/api/study/next", {"step": 1})
    assert status == 409 and body["error"] == "4 questions still unanswered"
    status, body = client.post("/api/study/train", {"drawing": PAPER_DRAWING})
    assert status == 409


def test_no_participant_reads_another(study_server: tuple[str, Store, object]) -> None:
    base, _, _ = study_server
    alice, bob, mallory = Client(base), Client(base), Client(base)
    _, state = alice.post("/api/study/enter", {"code": "alice"})
    alice.post("/api/study/next", {"step": 0})
    alice.post("/api/study/answer", {"step": 1, "item": "age", "value": 41})
    bob.post("/api/study/enter", {"code": "bob"})
    _, bob_state = bob.get("/api/study/state")
    assert bob_state["code"] == "bob" and "answers" not in bob_state
    bob.post("/api/study/next", {"step": 0})
    _, bob_state = bob.get("/api/study/state")
    assert bob_state["answers"] == {}
    # Knowing alice's code is not enough.
    status, body = mallory.post("/api/study/enter", {"code": "alice"})
    assert status == 400 and body["error"] == "the code alice is already in use"
    status, body = mallory.post("/api/study/enter", {"code": "alice", "resume_key": "WRONGKEY"})
    assert status == 400 and body["error"] == "this code and resume key do not match"
    assert mallory.get("/api/admin/progress")[0] == 403
    assert mallory.get("/api/admin/progress?token=admin-secre")[0] == 403
    # With the resume key (shown to alice), alice continues in another browser; the old session ends.
    status, resumed = Client(base).post("/api/study/enter", {"code": "alice", "resume_key": state["resume_key"].lower()})
    assert status == 200 and resumed["step"] == 1 and resumed["answers"] == {"age": "41"}
    assert alice.get("/api/study/state")[0] == 401


def test_train_in_study_mode_goes_through_the_session(study_server: tuple[str, Store, object]) -> None:
    base, _, _ = study_server
    status, body = Client(base).post("/api/train", {"source": "x"})
    assert status == 403


# -- the command -----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "args, code, text",
    [
        (["--study", "nope"], 1, "no study file 'nope'"),
        (["--port", "70000"], 2, "a port is from 0 to 65535"),
        (["--db", "x.db"], 2, "--db and --admin-token belong to --study"),
    ],
)
def test_the_command_refuses_bad_arguments(args: list[str], code: int, text: str) -> None:
    result = run_shieldlang("studio", *args, timeout=60)
    assert_no_traceback(result)
    assert result.returncode == code and text in result.stderr
