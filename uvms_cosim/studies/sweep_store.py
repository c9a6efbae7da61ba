"""The SQLite store of a sweep: one row per case, written by the client only.

Every case of a sweep is inserted as ``pending`` before anything runs; each result
then updates its row in a transaction of its own as soon as it arrives, so an
interrupted sweep (Ctrl-C, a dead client, a lost cluster) keeps every finished case
and ``--resume`` knows exactly what is left. The workers never open the file: only
the process that drives the sweep writes it, which keeps SQLite's single-writer
model trivially satisfied even when the workers are on other machines.

Statuses
    ``pending``  not run yet, or its result was lost (it runs again on resume);
    ``done``     finished, metrics recorded;
    ``failed``   finished with an error (its text recorded); not rerun on resume
                 unless asked, because a deterministic co-simulation fails again.
"""

from __future__ import annotations

import json
import sqlite3
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

SCHEMA_VERSION = 1
"""Layout of the store; a store of another layout is refused rather than misread."""

STATUSES = ("pending", "done", "failed")

_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (
    key   TEXT PRIMARY KEY,
    value TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS cases (
    case_id       TEXT PRIMARY KEY,
    idx           INTEGER NOT NULL,
    scenario      TEXT NOT NULL,
    scenario_file TEXT NOT NULL,
    overrides     TEXT NOT NULL,
    params        TEXT NOT NULL,
    status        TEXT NOT NULL DEFAULT 'pending'
                  CHECK (status IN ('pending', 'done', 'failed')),
    metrics       TEXT,
    error         TEXT,
    worker        TEXT,
    run_time      REAL,
    finished      REAL,
    runs          INTEGER NOT NULL DEFAULT 0
);
"""


@dataclass(frozen=True)
class CaseRow:
    """One row of the store.

    Attributes
    ----------
    case_id : the case's stable id.
    index : position of the case in the sweep's expansion order.
    scenario : the scenario label of the sweep file ("NN", "PD").
    scenario_file : the base scenario file (absolute path on the client).
    overrides : ``INSTANCE.VAR=VALUE`` texts applied to the base scenario, in order.
    params : target -> value of the overrides, for the table.
    status : "pending", "done" or "failed".
    metrics : the metrics dict of a finished case, else None.
    error : the error text of a failed case, else None.
    worker : the worker that ran it ("host:pid"), if any.
    run_time : s, wall time of the case on its worker.
    finished : UNIX time at which the client recorded the result.
    runs : how many results were recorded for it (1 normally; more after reruns).
    """

    case_id: str
    index: int
    scenario: str
    scenario_file: str
    overrides: tuple[str, ...]
    params: dict
    status: str
    metrics: dict | None
    error: str | None
    worker: str | None
    run_time: float | None
    finished: float | None
    runs: int


class StoreError(RuntimeError):
    """The store cannot be used as asked (exists without resume, other layout, ...)."""


class SweepStore:
    """A sweep's SQLite file; open it with :meth:`open`.

    Parameters
    ----------
    path : the ``.sqlite`` file.
    connection : an open connection to it.
    """

    def __init__(self, path: Path, connection: sqlite3.Connection) -> None:
        self.path = path
        self._db = connection

    @classmethod
    def open(cls, path: str | Path, resume: bool = False) -> SweepStore:
        """Create a store, or open an existing one to resume.

        Parameters
        ----------
        path : the ``.sqlite`` file; its folder is created if missing.
        resume : allow an existing file (and keep its rows).

        Raises
        ------
        StoreError
            If the file exists and ``resume`` is false (results are never replaced
            silently), or if it is not a store of this layout.
        """
        path = Path(path)
        if path.exists() and not resume:
            raise StoreError(f"{path} already holds a sweep; continue it with --resume "
                             "or choose another --out")
        path.parent.mkdir(parents=True, exist_ok=True)
        # isolation_level=None: transactions are explicit (BEGIN IMMEDIATE ... COMMIT).
        db = sqlite3.connect(str(path), isolation_level=None)
        try:
            db.execute("PRAGMA journal_mode=WAL")
            # FULL: a committed case survives a power cut, not only a crash.
            db.execute("PRAGMA synchronous=FULL")
            db.executescript(_SCHEMA)
            version = db.execute("SELECT value FROM meta WHERE key = 'schema'").fetchone()
            if version is None:
                db.execute("INSERT INTO meta VALUES ('schema', ?)", (str(SCHEMA_VERSION),))
            elif version[0] != str(SCHEMA_VERSION):
                raise StoreError(f"{path} is a sweep store of layout {version[0]}, this "
                                 f"version reads layout {SCHEMA_VERSION}")
        except sqlite3.DatabaseError as exc:
            db.close()
            raise StoreError(f"{path} is not a sweep store: {exc}") from None
        except StoreError:
            db.close()
            raise
        return cls(path, db)

    def close(self) -> None:
        """Close the connection (every write is already committed)."""
        self._db.close()

    def __enter__(self) -> SweepStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ----------------------------------------------------------------- meta data
    def get_meta(self, key: str) -> str | None:
        """A value of the ``meta`` table, or None."""
        row = self._db.execute("SELECT value FROM meta WHERE key = ?", (key,)).fetchone()
        return None if row is None else row[0]

    def set_meta(self, key: str, value: str) -> None:
        """Set a value of the ``meta`` table."""
        with self._transaction():
            self._db.execute("INSERT OR REPLACE INTO meta VALUES (?, ?)", (key, value))

    # ----------------------------------------------------------------- cases
    def add_cases(self, cases: Iterable) -> int:
        """Insert the cases that are not in the store yet, as pending; return how many.

        ``cases`` are :class:`uvms_cosim.studies.sweep.Case` objects (or anything with the
        same attributes). Existing rows, finished or not, are left as they are.
        """
        rows = [(c.case_id, c.index, c.scenario, c.scenario_file,
                 json.dumps(list(c.overrides)), json.dumps(c.params)) for c in cases]
        with self._transaction():
            before = self._db.total_changes
            self._db.executemany(
                "INSERT OR IGNORE INTO cases (case_id, idx, scenario, scenario_file, "
                "overrides, params) VALUES (?, ?, ?, ?, ?, ?)", rows)
            return self._db.total_changes - before

    def record(self, case_id: str, status: str, metrics: dict | None = None,
               error: str | None = None, worker: str | None = None,
               run_time: float | None = None) -> None:
        """Record the result of one case and commit it at once.

        Raises
        ------
        KeyError
            If the case is not in the store.
        ValueError
            For a status other than "done" or "failed".
        """
        if status not in ("done", "failed"):
            raise ValueError(f"a result is 'done' or 'failed', got {status!r}")
        with self._transaction():
            cur = self._db.execute(
                "UPDATE cases SET status = ?, metrics = ?, error = ?, worker = ?, "
                "run_time = ?, finished = ?, runs = runs + 1 WHERE case_id = ?",
                (status, None if metrics is None else json.dumps(metrics), error, worker,
                 run_time, time.time(), case_id))
            if cur.rowcount != 1:
                raise KeyError(case_id)

    def reset(self, case_ids: Iterable[str]) -> None:
        """Mark cases pending again (to rerun failed cases)."""
        with self._transaction():
            self._db.executemany("UPDATE cases SET status = 'pending' WHERE case_id = ?",
                                 [(c,) for c in case_ids])

    def statuses(self) -> dict[str, str]:
        """case id -> status of every row."""
        return dict(self._db.execute("SELECT case_id, status FROM cases"))

    def rows(self, case_ids: Sequence[str] | None = None) -> list[CaseRow]:
        """The rows in expansion order; only ``case_ids`` when given."""
        out = [_row(r) for r in self._db.execute(
            "SELECT case_id, idx, scenario, scenario_file, overrides, params, status, "
            "metrics, error, worker, run_time, finished, runs FROM cases ORDER BY idx, "
            "case_id")]
        if case_ids is not None:
            wanted = set(case_ids)
            out = [r for r in out if r.case_id in wanted]
        return out

    # ----------------------------------------------------------------- internals
    def _transaction(self) -> _Transaction:
        return _Transaction(self._db)


class _Transaction:
    """BEGIN IMMEDIATE ... COMMIT, or ROLLBACK on an exception."""

    def __init__(self, db: sqlite3.Connection) -> None:
        self._db = db

    def __enter__(self) -> None:
        self._db.execute("BEGIN IMMEDIATE")

    def __exit__(self, kind, value, tb) -> None:
        self._db.execute("ROLLBACK" if kind is not None else "COMMIT")


def _row(r: tuple) -> CaseRow:
    return CaseRow(r[0], r[1], r[2], r[3], tuple(json.loads(r[4])), json.loads(r[5]), r[6],
                   None if r[7] is None else json.loads(r[7]), r[8], r[9], r[10], r[11],
                   r[12])

