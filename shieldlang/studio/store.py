"""The study's answers in SQLite: one file, WAL, every answer in its own transaction.

A participant's session is a row of `participants` (their code, the order of conditions, the
step they are on); an answer is a row of `answers`, written and committed the moment it is
given, so killing the server at any moment loses nothing already answered and the participant
resumes where they were. A session is proved by a random token held in the participant's
browser cookie; the database keeps only its SHA-256, and every read of answers goes through
that token, so no participant can read another's. A short resume key, shown to the participant
at the start, lets them continue from another browser.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import secrets
import sqlite3
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from shieldlang.errors import DataError

SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS participants (
    code TEXT PRIMARY KEY,
    position INTEGER UNIQUE NOT NULL,
    token_sha256 TEXT NOT NULL,
    resume_key TEXT NOT NULL,
    conditions TEXT NOT NULL,
    step INTEGER NOT NULL DEFAULT 0,
    created TEXT NOT NULL,
    updated TEXT NOT NULL,
    finished TEXT
);
CREATE TABLE IF NOT EXISTS answers (
    code TEXT NOT NULL REFERENCES participants(code),
    questionnaire TEXT NOT NULL,
    condition TEXT NOT NULL,
    item TEXT NOT NULL,
    factor TEXT NOT NULL,
    value TEXT NOT NULL,
    answered TEXT NOT NULL,
    PRIMARY KEY (code, questionnaire, condition, item)
);
CREATE TABLE IF NOT EXISTS runs (
    id INTEGER PRIMARY KEY,
    code TEXT NOT NULL REFERENCES participants(code),
    condition TEXT NOT NULL,
    drawing TEXT NOT NULL,
    spec TEXT NOT NULL,
    summary TEXT NOT NULL,
    finished TEXT NOT NULL
);
"""

#: The columns of the CSV export, which `shieldlang analyze` reads back.
CSV_COLUMNS = ("participant", "position", "condition", "questionnaire", "factor", "item", "value", "answered")
_RESUME_ALPHABET = "ABCDEFGHJKLMNPQRSTUVWXYZ23456789"  # no 0/O, 1/I: read off a screen and typed back


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="milliseconds")


def _sha(token: str) -> str:
    return hashlib.sha256(token.encode("utf-8")).hexdigest()


@dataclass(frozen=True)
class Participant:
    code: str
    position: int
    """the order of enrolment, from 0: the row of the Latin square"""
    conditions: tuple[str, ...]
    step: int
    resume_key: str
    created: str
    updated: str
    finished: str | None


class Store:
    """The study database. Thread-safe: one connection, one lock, one transaction per write."""

    def __init__(self, path: str | Path, study_source: str = "") -> None:
        self.path = str(path)
        try:
            self._db = sqlite3.connect(self.path, check_same_thread=False, isolation_level=None, timeout=10)
            self._db.row_factory = sqlite3.Row
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.execute("PRAGMA synchronous=FULL")
            self._db.execute("PRAGMA foreign_keys=ON")
            self._db.executescript(SCHEMA)
        except sqlite3.DatabaseError as error:
            raise DataError(
                f"cannot open the study database: {error}",
                hint="give a new file name with --db, or a database this command wrote",
                where=self.path,
            ) from None
        self._lock = threading.Lock()
        if study_source:
            self._bind_study(study_source)

    def close(self) -> None:
        with self._lock:
            self._db.close()

    @contextmanager
    def _transaction(self) -> Iterator[sqlite3.Connection]:
        with self._lock:
            self._db.execute("BEGIN IMMEDIATE")
            try:
                yield self._db
            except BaseException:
                self._db.execute("ROLLBACK")
                raise
            self._db.execute("COMMIT")

    def _bind_study(self, source: str) -> None:
        """A database holds one study: the study file's text is stored at the first start and
        a later start with a different file is refused (the answers would not match it)."""
        digest = _sha(source)
        with self._transaction() as db:
            row = db.execute("SELECT value FROM meta WHERE key = 'study_sha256'").fetchone()
            if row is None:
                db.execute("INSERT INTO meta VALUES ('study_sha256', ?), ('study', ?), ('created', ?)", (digest, source, _now()))
            elif row["value"] != digest:
                raise DataError(
                    "this database belongs to a different study file",
                    hint="start a new study with a new --db file; the database keeps the study file it began with",
                    where=self.path,
                )

    def study_source(self) -> str | None:
        with self._lock:
            row = self._db.execute("SELECT value FROM meta WHERE key = 'study'").fetchone()
        return None if row is None else str(row["value"])

    # -- participants ---------------------------------------------------------------------------

    def enroll(self, code: str, order_for: Any) -> tuple[Participant, str]:
        """A new participant with `code`: (participant, session token). `order_for(position)`
        gives their conditions; the position is taken in the same transaction, so two people
        enrolling at once never share a row of the Latin square. DataError if the code is taken."""
        token = secrets.token_urlsafe(32)
        resume = "".join(secrets.choice(_RESUME_ALPHABET) for _ in range(8))
        now = _now()
        with self._transaction() as db:
            if db.execute("SELECT 1 FROM participants WHERE code = ?", (code,)).fetchone():
                raise DataError(
                    f"the code {code} is already in use",
                    hint="to continue that session, enter its resume key too; otherwise ask the researcher for your code",
                    where="code",
                )
            position = int(db.execute("SELECT COUNT(*) FROM participants").fetchone()[0])
            conditions = list(order_for(position))
            db.execute(
                "INSERT INTO participants (code, position, token_sha256, resume_key, conditions, step, created, updated) VALUES (?, ?, ?, ?, ?, 0, ?, ?)",
                (code, position, _sha(token), resume, json.dumps(conditions), now, now),
            )
        participant = self.participant_by_token(token)
        assert participant is not None
        return participant, token

    def resume(self, code: str, resume_key: str) -> tuple[Participant, str]:
        """A new session token for `code`, if `resume_key` is theirs (the old token stops working)."""
        token = secrets.token_urlsafe(32)
        with self._transaction() as db:
            row = db.execute("SELECT resume_key FROM participants WHERE code = ?", (code,)).fetchone()
            if row is None or not secrets.compare_digest(str(row["resume_key"]), resume_key.strip().upper()):
                raise DataError(
                    "this code and resume key do not match", hint="check both; the researcher can look the key up", where="code"
                )
            db.execute("UPDATE participants SET token_sha256 = ?, updated = ? WHERE code = ?", (_sha(token), _now(), code))
        participant = self.participant_by_token(token)
        assert participant is not None
        return participant, token

    def participant_by_token(self, token: str | None) -> Participant | None:
        if not token:
            return None
        with self._lock:
            row = self._db.execute("SELECT * FROM participants WHERE token_sha256 = ?", (_sha(token),)).fetchone()
        return None if row is None else _participant(row)

    def participants(self) -> list[Participant]:
        with self._lock:
            rows = self._db.execute("SELECT * FROM participants ORDER BY position").fetchall()
        return [_participant(row) for row in rows]

    def advance(self, code: str, from_step: int, finished: bool) -> int:
        """Move `code` from step `from_step` to the next (only from there: a double click, or two
        tabs, cannot skip a screen). Returns the step it is on now."""
        now = _now()
        with self._transaction() as db:
            db.execute(
                "UPDATE participants SET step = step + 1, updated = ?, finished = CASE WHEN ? THEN ? ELSE finished END WHERE code = ? AND step = ?",
                (now, finished, now, code, from_step),
            )
            return int(db.execute("SELECT step FROM participants WHERE code = ?", (code,)).fetchone()[0])

    # -- answers --------------------------------------------------------------------------------

    def answer(self, code: str, questionnaire: str, condition: str | None, item: str, factor: str, value: str) -> None:
        """Store one answer (replacing an earlier answer to the same item), committed at once."""
        with self._transaction() as db:
            db.execute(
                "INSERT INTO answers VALUES (?, ?, ?, ?, ?, ?, ?) ON CONFLICT (code, questionnaire, condition, item) "
                "DO UPDATE SET value = excluded.value, answered = excluded.answered, factor = excluded.factor",
                (code, questionnaire, condition or "", item, factor, value, _now()),
            )
            db.execute("UPDATE participants SET updated = ? WHERE code = ?", (_now(), code))

    def answers(self, code: str, questionnaire: str, condition: str | None) -> dict[str, str]:
        """One participant's answers to one questionnaire (of one condition): item -> value."""
        with self._lock:
            rows = self._db.execute(
                "SELECT item, value FROM answers WHERE code = ? AND questionnaire = ? AND condition = ?",
                (code, questionnaire, condition or ""),
            ).fetchall()
        return {str(r["item"]): str(r["value"]) for r in rows}

    def count_answers(self) -> int:
        with self._lock:
            return int(self._db.execute("SELECT COUNT(*) FROM answers").fetchone()[0])

    def answer_counts(self) -> dict[str, int]:
        with self._lock:
            rows = self._db.execute("SELECT code, COUNT(*) AS n FROM answers GROUP BY code").fetchall()
        return {str(r["code"]): int(r["n"]) for r in rows}

    # -- runs -----------------------------------------------------------------------------------

    def save_run(self, code: str, condition: str, drawing: dict[str, Any], spec: str, summary: dict[str, Any]) -> None:
        with self._transaction() as db:
            db.execute(
                "INSERT INTO runs (code, condition, drawing, spec, summary, finished) VALUES (?, ?, ?, ?, ?, ?)",
                (code, condition, json.dumps(drawing), spec, json.dumps(summary), _now()),
            )

    def last_run(self, code: str, condition: str | None = None) -> dict[str, Any] | None:
        query = "SELECT * FROM runs WHERE code = ?" + (" AND condition = ?" if condition else "") + " ORDER BY id DESC LIMIT 1"
        with self._lock:
            row = self._db.execute(query, (code, condition) if condition else (code,)).fetchone()
        if row is None:
            return None
        return {
            "condition": row["condition"],
            "drawing": json.loads(row["drawing"]),
            "spec": row["spec"],
            "summary": json.loads(row["summary"]),
        }

    # -- export ---------------------------------------------------------------------------------

    def rows(self) -> list[dict[str, Any]]:
        """Every answer in long form (CSV_COLUMNS); `position` is the condition's place (1..n)
        in the participant's order, empty for questionnaires given outside a condition."""
        with self._lock:
            rows = self._db.execute(
                "SELECT a.*, p.conditions FROM answers a JOIN participants p ON p.code = a.code ORDER BY p.position, a.rowid"
            ).fetchall()
        out = []
        for row in rows:
            order = json.loads(row["conditions"])
            condition = str(row["condition"])
            out.append(
                {
                    "participant": row["code"],
                    "position": order.index(condition) + 1 if condition in order else "",
                    "condition": condition,
                    "questionnaire": row["questionnaire"],
                    "factor": row["factor"],
                    "item": row["item"],
                    "value": row["value"],
                    "answered": row["answered"],
                }
            )
        return out

    def export_csv(self) -> str:
        buffer = io.StringIO()
        writer = csv.DictWriter(buffer, fieldnames=CSV_COLUMNS, lineterminator="\n")
        writer.writeheader()
        writer.writerows(self.rows())
        return buffer.getvalue()


def _participant(row: sqlite3.Row) -> Participant:
    return Participant(
        code=str(row["code"]),
        position=int(row["position"]),
        conditions=tuple(json.loads(row["conditions"])),
        step=int(row["step"]),
        resume_key=str(row["resume_key"]),
        created=str(row["created"]),
        updated=str(row["updated"]),
        finished=row["finished"],
    )
