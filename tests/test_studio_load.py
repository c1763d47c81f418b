"""A bounded load test: 20 participants at once against one `shieldlang studio --study` on
127.0.0.1, each going through a whole session (training included); every answer must be in
the database, each participant's with their own values, none lost and none crossed."""

from __future__ import annotations

import sqlite3
import threading
from pathlib import Path

import pytest

from shieldlang.studio.study import load_study
from tests.studio_helpers import Client, StudioProcess, complete_session, quick_study

PARTICIPANTS = 20

#: The paper's conditions and transparency items only: the same sessions in fewer answers, so
#: the everyday test stays short (every answer is a synced transaction: the disk sets the pace).
SHORT_STUDY = """
title = "load test"
conditions = ["L1", "L2", "L3", "L4"]
episodes = 2
[[questionnaire]]
id = "bias"
when = "before"
items = [{ id = "negative_bias", factor = "Negative bias", text = "Negative towards robots?" }]
[[questionnaire]]
id = "transparency"
items = [
  { id = "legibility", factor = "Legibility", text = "Why?" },
  { id = "predictability", factor = "Predictability", text = "What next?" },
  { id = "expectability", factor = "Expectability", text = "As expected?" },
]
"""


@pytest.mark.parametrize("which", ["short", pytest.param("paper", marks=pytest.mark.slow)])
def test_twenty_simultaneous_sessions_lose_no_answer(tmp_path: Path, which: str) -> None:
    if which == "short":
        study = tmp_path / "short.toml"
        study.write_text(SHORT_STUDY)
    else:
        study = quick_study(tmp_path, episodes=2)
    definition = load_study(str(study))
    db = tmp_path / "load.db"
    studio = StudioProcess("--study", str(study), "--db", str(db), "--admin-token", "tok").start()
    assert studio.url.startswith("http://127.0.0.1:")
    start = threading.Barrier(PARTICIPANTS)
    failures: list[str] = []

    def participant(index: int) -> None:
        try:
            start.wait(30)
            complete_session(Client(studio.url), f"L{index:02d}", value=index % 7 + 1)
        except BaseException as error:  # reported below, with the participant
            failures.append(f"participant {index}: {error!r}")

    threads = [threading.Thread(target=participant, args=(i,)) for i in range(PARTICIPANTS)]
    try:
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join(240)
        assert failures == []
        status, progress = Client(studio.url).get("/api/admin/progress", headers={"Authorization": "Bearer tok"})
    finally:
        studio.stop()
    per_session = sum(len(q.items) * (4 if q.when == "after-each" else 1) for q in definition.questionnaires)
    per_condition = sum(len(q.items) for q in definition.questionnaires if q.when == "after-each")
    assert status == 200 and progress["answers"] == PARTICIPANTS * per_session
    with sqlite3.connect(db) as connection:
        rows = connection.execute("SELECT code, value FROM answers WHERE condition != '' ").fetchall()
        finished = connection.execute("SELECT COUNT(*) FROM participants WHERE finished IS NOT NULL").fetchone()[0]
        positions = sorted(p for (p,) in connection.execute("SELECT position FROM participants"))
        runs = connection.execute("SELECT COUNT(*) FROM runs").fetchone()[0]
    assert finished == PARTICIPANTS and positions == list(range(PARTICIPANTS)) and runs == 4 * PARTICIPANTS
    assert len(rows) == PARTICIPANTS * 4 * per_condition
    for code, value in rows:  # every Likert answer is its participant's own
        assert value == str(int(code[1:]) % 7 + 1), (code, value)
