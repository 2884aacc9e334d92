"""Persistence behind one small interface: jobs, their plan revisions, every transition, and the
job-level events a late or reconnecting client replays.

`JobStore` is the interface the job engine uses; `SQLiteStore` is the default (one file, WAL,
synchronous=FULL so that "the operator approved revision N" survives a pulled battery, not only a
crash, for the transitions that matter (confirm, the flight's outcome, interrupted), NORMAL for
the rest (a commit then survives a crash or kill -9, and costs ~0.01 ms instead of an fsync's
~3 ms: twenty jobs writing their progress would otherwise queue every read behind fsyncs).
A PostgreSQL store would implement the same methods. The store knows no job rules: the
engine passes the state it expects and the store does a compare-and-set.

All methods are synchronous and are called through `AsyncStore`, which runs them on one dedicated
thread owning the one connection (no sqlite3 call on the event loop, one writer by construction).
"""
from __future__ import annotations

import asyncio
import itertools
import json
import queue
import sqlite3
import threading
from concurrent.futures import Future
import time
from pathlib import Path
from typing import Any, Callable, Protocol

SCHEMA = """
CREATE TABLE IF NOT EXISTS jobs (
  id TEXT PRIMARY KEY,
  seq INTEGER NOT NULL,
  created_at REAL NOT NULL,
  updated_at REAL NOT NULL,
  state TEXT NOT NULL,
  revision INTEGER NOT NULL DEFAULT 0,
  scene_id TEXT NOT NULL,
  idempotency_key TEXT UNIQUE,
  doc TEXT NOT NULL
);
CREATE INDEX IF NOT EXISTS jobs_state ON jobs(state);
CREATE TABLE IF NOT EXISTS revisions (
  job_id TEXT NOT NULL REFERENCES jobs(id),
  revision INTEGER NOT NULL,
  created_at REAL NOT NULL,
  source TEXT NOT NULL,
  doc TEXT NOT NULL,
  PRIMARY KEY (job_id, revision)
);
CREATE TABLE IF NOT EXISTS transitions (
  id INTEGER PRIMARY KEY AUTOINCREMENT,
  job_id TEXT NOT NULL REFERENCES jobs(id),
  t REAL NOT NULL,
  from_state TEXT,
  to_state TEXT NOT NULL,
  event TEXT NOT NULL,
  detail TEXT NOT NULL DEFAULT ''
);
CREATE INDEX IF NOT EXISTS transitions_job ON transitions(job_id);
CREATE TABLE IF NOT EXISTS events (
  id INTEGER PRIMARY KEY AUTOINCREMENT,
  job_id TEXT NOT NULL,
  t REAL NOT NULL,
  kind TEXT NOT NULL,
  data TEXT NOT NULL
);
CREATE INDEX IF NOT EXISTS events_job ON events(job_id, id);
CREATE TABLE IF NOT EXISTS tasks (
  id TEXT PRIMARY KEY,
  seq INTEGER NOT NULL,
  created_at REAL NOT NULL,
  updated_at REAL NOT NULL,
  state TEXT NOT NULL,
  doc TEXT NOT NULL
);
CREATE INDEX IF NOT EXISTS tasks_state ON tasks(state);
"""


class StaleState(Exception):
    """The job was not in the expected state (someone else moved it first)."""

    def __init__(self, current: str | None):
        super().__init__(current)
        self.current = current


class JobStore(Protocol):
    def create_job(self, job: dict[str, Any], idempotency_key: str | None) -> dict[str, Any]: ...
    def get_job(self, job_id: str) -> dict[str, Any] | None: ...
    def get_job_by_key(self, key: str) -> dict[str, Any] | None: ...
    def list_jobs(self, states: list[str] | None, limit: int, offset: int) -> tuple[list[dict[str, Any]], int]: ...
    def transition(self, job_id: str, expect: str, to: str, event: str, detail: str,
                   updates: dict[str, Any], revision: int | None = None, durable: bool = False) -> dict[str, Any]: ...
    def update_doc(self, job_id: str, updates: dict[str, Any]) -> dict[str, Any]: ...
    def add_revision(self, job_id: str, revision: int, source: str, doc: dict[str, Any]) -> None: ...
    def get_revision(self, job_id: str, revision: int) -> dict[str, Any] | None: ...
    def list_revisions(self, job_id: str) -> list[dict[str, Any]]: ...
    def transitions(self, job_id: str) -> list[dict[str, Any]]: ...
    def job_view(self, job_id: str) -> tuple[dict[str, Any] | None, list[dict[str, Any]], list[dict[str, Any]]]:
        """get_job + transitions + list_revisions in one call (one hop to the store's thread)."""
    def add_event(self, job_id: str, kind: str, data: dict[str, Any]) -> int: ...
    def events_after(self, job_id: str, after_id: int) -> list[dict[str, Any]]: ...
    def jobs_in_states(self, states: list[str]) -> list[dict[str, Any]]: ...
    def create_task(self, task: dict[str, Any]) -> dict[str, Any]: ...
    def get_task(self, task_id: str) -> dict[str, Any] | None: ...
    def save_task(self, task: dict[str, Any], durable: bool = False) -> dict[str, Any]: ...
    def list_tasks(self, limit: int, offset: int) -> tuple[list[dict[str, Any]], int]: ...
    def tasks_in_states(self, states: list[str]) -> list[dict[str, Any]]: ...
    def close(self) -> None: ...


class SQLiteStore:
    """JobStore on one SQLite file. Not thread-safe by itself: AsyncStore serialises the calls."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.db = sqlite3.connect(str(self.path), timeout=5.0, isolation_level=None, check_same_thread=False)
        self.db.row_factory = sqlite3.Row
        self.db.execute("PRAGMA journal_mode=WAL")
        self.db.execute("PRAGMA synchronous=NORMAL")
        self.db.execute("PRAGMA foreign_keys=ON")
        self.db.executescript(SCHEMA)
        self.sqlite_version = sqlite3.sqlite_version

    # -- helpers
    def _tx(self, fn: Callable[[sqlite3.Connection], Any], durable: bool = False) -> Any:
        if durable:
            self.db.execute("PRAGMA synchronous=FULL")
        try:
            self.db.execute("BEGIN IMMEDIATE")
            try:
                out = fn(self.db)
            except BaseException:
                self.db.execute("ROLLBACK")
                raise
            self.db.execute("COMMIT")
        finally:
            if durable:
                self.db.execute("PRAGMA synchronous=NORMAL")
        return out

    @staticmethod
    def _row(r: sqlite3.Row | None) -> dict[str, Any] | None:
        if r is None:
            return None
        doc = json.loads(r["doc"])
        doc.update(id=r["id"], state=r["state"], revision=r["revision"], scene_id=r["scene_id"],
                   created_at=r["created_at"], updated_at=r["updated_at"])
        return doc

    # -- jobs
    def create_job(self, job: dict[str, Any], idempotency_key: str | None) -> dict[str, Any]:
        now = time.time()
        core = {k: job[k] for k in ("id", "state", "scene_id")}
        doc = {k: v for k, v in job.items() if k not in ("id", "state", "revision", "scene_id", "created_at", "updated_at")}

        def fn(db):
            seq = db.execute("SELECT COALESCE(MAX(seq), 0) + 1 FROM jobs").fetchone()[0]
            db.execute("INSERT INTO jobs (id, seq, created_at, updated_at, state, revision, scene_id, idempotency_key, doc) "
                       "VALUES (?, ?, ?, ?, ?, 0, ?, ?, ?)",
                       (core["id"], seq, now, now, core["state"], core["scene_id"], idempotency_key, json.dumps(doc)))
            db.execute("INSERT INTO transitions (job_id, t, from_state, to_state, event, detail) VALUES (?, ?, NULL, ?, 'create', '')",
                       (core["id"], now, core["state"]))
        self._tx(fn)
        return self.get_job(core["id"])

    def get_job(self, job_id: str) -> dict[str, Any] | None:
        return self._row(self.db.execute("SELECT * FROM jobs WHERE id = ?", (job_id,)).fetchone())

    def get_job_by_key(self, key: str) -> dict[str, Any] | None:
        return self._row(self.db.execute("SELECT * FROM jobs WHERE idempotency_key = ?", (key,)).fetchone())

    def list_jobs(self, states, limit, offset):
        where, args = "", []
        if states:
            where = f"WHERE state IN ({','.join('?' * len(states))})"
            args = list(states)
        total = self.db.execute(f"SELECT COUNT(*) FROM jobs {where}", args).fetchone()[0]
        rows = self.db.execute(f"SELECT * FROM jobs {where} ORDER BY seq DESC LIMIT ? OFFSET ?", [*args, limit, offset]).fetchall()
        return [self._row(r) for r in rows], int(total)

    def transition(self, job_id, expect, to, event, detail, updates, revision=None, durable=False):
        """Compare-and-set: move job from `expect` to `to` (recording the transition) and merge
        `updates` into its document, or raise StaleState with the state it really is in."""
        now = time.time()

        def fn(db):
            r = db.execute("SELECT state, revision, doc FROM jobs WHERE id = ?", (job_id,)).fetchone()
            if r is None:
                raise KeyError(job_id)
            if r["state"] != expect:
                raise StaleState(r["state"])
            doc = json.loads(r["doc"])
            doc.update(updates)
            rev = r["revision"] if revision is None else revision
            db.execute("UPDATE jobs SET state = ?, revision = ?, doc = ?, updated_at = ? WHERE id = ? AND state = ?",
                       (to, rev, json.dumps(doc), now, job_id, expect))
            db.execute("INSERT INTO transitions (job_id, t, from_state, to_state, event, detail) VALUES (?, ?, ?, ?, ?, ?)",
                       (job_id, now, expect, to, event, detail))
        self._tx(fn, durable)
        return self.get_job(job_id)

    def update_doc(self, job_id, updates):
        now = time.time()

        def fn(db):
            r = db.execute("SELECT doc FROM jobs WHERE id = ?", (job_id,)).fetchone()
            if r is None:
                raise KeyError(job_id)
            doc = json.loads(r["doc"])
            doc.update(updates)
            db.execute("UPDATE jobs SET doc = ?, updated_at = ? WHERE id = ?", (json.dumps(doc), now, job_id))
        self._tx(fn)
        return self.get_job(job_id)

    def jobs_in_states(self, states):
        rows = self.db.execute(f"SELECT * FROM jobs WHERE state IN ({','.join('?' * len(states))})", list(states)).fetchall()
        return [self._row(r) for r in rows]

    # -- revisions
    def add_revision(self, job_id, revision, source, doc):
        self._tx(lambda db: db.execute("INSERT INTO revisions (job_id, revision, created_at, source, doc) VALUES (?, ?, ?, ?, ?)",
                                       (job_id, revision, time.time(), source, json.dumps(doc))))

    def get_revision(self, job_id, revision):
        r = self.db.execute("SELECT * FROM revisions WHERE job_id = ? AND revision = ?", (job_id, revision)).fetchone()
        if r is None:
            return None
        return {"revision": r["revision"], "created_at": r["created_at"], "source": r["source"], **json.loads(r["doc"])}

    def list_revisions(self, job_id):
        # the summary fields only: SQLite reads them out of the stored plan, which is not parsed here
        rows = self.db.execute("SELECT revision, created_at, source, json_extract(doc, '$.pixel') AS pixel, "
                               "json_extract(doc, '$.status') AS status, json_extract(doc, '$.message') AS message, "
                               "json_extract(doc, '$.made_by') AS made_by, json_extract(doc, '$.refinement.yaw_deg') AS yaw_deg "
                               "FROM revisions WHERE job_id = ? ORDER BY revision", (job_id,)).fetchall()
        return [{"revision": r["revision"], "created_at": r["created_at"], "source": r["source"],
                 "pixel": None if r["pixel"] is None else json.loads(r["pixel"]), "status": r["status"],
                 "message": r["message"], "made_by": None if r["made_by"] is None else json.loads(r["made_by"]),
                 "yaw_deg": r["yaw_deg"]}
                for r in rows]

    def job_view(self, job_id):
        job = self.get_job(job_id)
        if job is None:
            return None, [], []
        return job, self.transitions(job_id), self.list_revisions(job_id)

    # -- history
    def transitions(self, job_id):
        rows = self.db.execute("SELECT t, from_state, to_state, event, detail FROM transitions WHERE job_id = ? ORDER BY id",
                               (job_id,)).fetchall()
        return [{"t": r["t"], "from_state": r["from_state"], "to_state": r["to_state"], "event": r["event"],
                 "detail": r["detail"]} for r in rows]

    def add_event(self, job_id, kind, data):
        cur = self.db.execute("INSERT INTO events (job_id, t, kind, data) VALUES (?, ?, ?, ?)",
                              (job_id, time.time(), kind, json.dumps(data)))
        return int(cur.lastrowid)

    def events_after(self, job_id, after_id):
        rows = self.db.execute("SELECT id, t, kind, data FROM events WHERE job_id = ? AND id > ? ORDER BY id LIMIT 10000",
                               (job_id, after_id)).fetchall()
        return [{"id": r["id"], "t": r["t"], "kind": r["kind"], "data": json.loads(r["data"])} for r in rows]

    # -- multi-step tasks (server/tasks.py): one document per task, its steps inside
    @staticmethod
    def _task_row(r: sqlite3.Row | None) -> dict[str, Any] | None:
        if r is None:
            return None
        return {**json.loads(r["doc"]), "id": r["id"], "state": r["state"], "created_at": r["created_at"],
                "updated_at": r["updated_at"]}

    def create_task(self, task: dict[str, Any]) -> dict[str, Any]:
        now = time.time()
        doc = {k: v for k, v in task.items() if k not in ("id", "state", "created_at", "updated_at")}

        def fn(db):
            seq = db.execute("SELECT COALESCE(MAX(seq), 0) + 1 FROM tasks").fetchone()[0]
            db.execute("INSERT INTO tasks (id, seq, created_at, updated_at, state, doc) VALUES (?, ?, ?, ?, ?, ?)",
                       (task["id"], seq, now, now, task["state"], json.dumps(doc)))
        self._tx(fn)
        return self.get_task(task["id"])

    def get_task(self, task_id: str) -> dict[str, Any] | None:
        return self._task_row(self.db.execute("SELECT * FROM tasks WHERE id = ?", (task_id,)).fetchone())

    def save_task(self, task: dict[str, Any], durable: bool = False) -> dict[str, Any]:
        """Write the task's state and document as they are now (the task runner is its only writer)."""
        doc = {k: v for k, v in task.items() if k not in ("id", "state", "created_at", "updated_at")}
        self._tx(lambda db: db.execute("UPDATE tasks SET state = ?, doc = ?, updated_at = ? WHERE id = ?",
                                       (task["state"], json.dumps(doc), time.time(), task["id"])), durable)
        return self.get_task(task["id"])

    def list_tasks(self, limit: int, offset: int) -> tuple[list[dict[str, Any]], int]:
        total = self.db.execute("SELECT COUNT(*) FROM tasks").fetchone()[0]
        rows = self.db.execute("SELECT * FROM tasks ORDER BY seq DESC LIMIT ? OFFSET ?", (limit, offset)).fetchall()
        return [self._task_row(r) for r in rows], int(total)

    def tasks_in_states(self, states: list[str]) -> list[dict[str, Any]]:
        rows = self.db.execute(f"SELECT * FROM tasks WHERE state IN ({','.join('?' * len(states))})", list(states)).fetchall()
        return [self._task_row(r) for r in rows]

    def close(self) -> None:
        try:
            self.db.execute("PRAGMA wal_checkpoint(TRUNCATE)")
        finally:
            self.db.close()


Job = dict[str, Any]


class AsyncStore:
    """The store for the event loop: every call runs on one dedicated thread owning the one
    connection (the loop never touches sqlite3, and the WAL-reset bug of SQLite < 3.51.3 needs two
    connections), one typed coroutine per JobStore method.

    Reads go before queued writes: twenty jobs finishing together queue a few hundred event and
    transition writes, and a GET /jobs/{id} waiting behind them took 90-120 ms. A coroutine that
    writes and then reads still sees its write (it awaits the write first); a read racing another
    job's write sees the state before or after it, as it would anyway."""

    READ, WRITE, STOP = 0, 1, 2   # queue priorities

    def __init__(self, store: JobStore):
        self.store = store
        self._q: queue.PriorityQueue = queue.PriorityQueue()
        self._seq = itertools.count()
        self._closed = False
        self._thread = threading.Thread(target=self._run, name="store", daemon=True)
        self._thread.start()

    @property
    def sqlite_version(self) -> str | None:
        return getattr(self.store, "sqlite_version", None)

    # -- jobs
    async def create_job(self, job: Job, idempotency_key: str | None) -> Job:
        return await self._call(self.WRITE, self.store.create_job, job, idempotency_key)

    async def get_job(self, job_id: str) -> Job | None:
        return await self._call(self.READ, self.store.get_job, job_id)

    async def get_job_by_key(self, key: str) -> Job | None:
        return await self._call(self.READ, self.store.get_job_by_key, key)

    async def list_jobs(self, states: list[str] | None, limit: int, offset: int) -> tuple[list[Job], int]:
        return await self._call(self.READ, self.store.list_jobs, states, limit, offset)

    async def jobs_in_states(self, states: list[str]) -> list[Job]:
        return await self._call(self.READ, self.store.jobs_in_states, states)

    async def job_view(self, job_id: str) -> tuple[Job | None, list[dict[str, Any]], list[dict[str, Any]]]:
        return await self._call(self.READ, self.store.job_view, job_id)

    async def transition(self, job_id: str, expect: str, to: str, event: str, detail: str, updates: dict[str, Any],
                         revision: int | None = None, durable: bool = False) -> Job:
        """Compare-and-set (see SQLiteStore.transition): StaleState when the job is not in `expect`."""
        return await self._call(self.WRITE, self.store.transition, job_id, expect, to, event, detail, updates,
                                revision, durable)

    async def update_doc(self, job_id: str, updates: dict[str, Any]) -> Job:
        return await self._call(self.WRITE, self.store.update_doc, job_id, updates)

    # -- revisions and events
    async def add_revision(self, job_id: str, revision: int, source: str, doc: dict[str, Any]) -> None:
        await self._call(self.WRITE, self.store.add_revision, job_id, revision, source, doc)

    async def get_revision(self, job_id: str, revision: int) -> dict[str, Any] | None:
        return await self._call(self.READ, self.store.get_revision, job_id, revision)

    async def add_event(self, job_id: str, kind: str, data: dict[str, Any]) -> int:
        return await self._call(self.WRITE, self.store.add_event, job_id, kind, data)

    async def events_after(self, job_id: str, after_id: int) -> list[dict[str, Any]]:
        return await self._call(self.READ, self.store.events_after, job_id, after_id)

    # -- tasks
    async def create_task(self, task: dict[str, Any]) -> dict[str, Any]:
        return await self._call(self.WRITE, self.store.create_task, task)

    async def get_task(self, task_id: str) -> dict[str, Any] | None:
        return await self._call(self.READ, self.store.get_task, task_id)

    async def save_task(self, task: dict[str, Any], durable: bool = False) -> dict[str, Any]:
        return await self._call(self.WRITE, self.store.save_task, task, durable)

    async def list_tasks(self, limit: int, offset: int) -> tuple[list[dict[str, Any]], int]:
        return await self._call(self.READ, self.store.list_tasks, limit, offset)

    async def tasks_in_states(self, states: list[str]) -> list[dict[str, Any]]:
        return await self._call(self.READ, self.store.tasks_in_states, states)

    # -- the thread
    def _run(self) -> None:
        while True:
            _, _, item = self._q.get()
            if item is None:
                return
            fn, args, done = item
            try:
                res = fn(*args)
            except BaseException as e:  # noqa: BLE001 - handed to the caller
                done(None, e)
            else:
                done(res, None)

    def _submit(self, priority: int, fn: Callable[..., Any], args: tuple, done) -> None:
        if self._closed:
            raise RuntimeError("the job store is closed")
        self._q.put((priority, next(self._seq), (fn, args, done)))

    async def _call(self, priority: int, fn: Callable[..., Any], *args):
        loop = asyncio.get_running_loop()
        fut = loop.create_future()

        def done(res, err):
            def settle():
                if fut.cancelled():
                    return
                fut.set_exception(err) if err is not None else fut.set_result(res)
            loop.call_soon_threadsafe(settle)
        self._submit(priority, fn, args, done)
        return await fut

    def _call_sync(self, priority: int, fn: Callable[..., Any], *args):
        f: Future = Future()
        self._submit(priority, fn, args, lambda res, err: f.set_exception(err) if err is not None else f.set_result(res))
        return f.result()

    def close(self) -> None:
        """Outside the loop (shutdown): checkpoints and closes the connection, then ends the thread."""
        if self._closed:
            return
        self._call_sync(self.WRITE, self.store.close)
        self._closed = True
        self._q.put((self.STOP, next(self._seq), None))
        self._thread.join(10)


def open_store(url: str) -> JobStore:
    """'sqlite:///path/to/file.db' (or a bare path). Other schemes name the store to implement."""
    if url.startswith("sqlite:///"):
        return SQLiteStore(url[len("sqlite:///"):])
    if "://" not in url:
        return SQLiteStore(url)
    scheme = url.split("://", 1)[0]
    raise ValueError(f"database URL scheme {scheme!r} is not supported yet: use sqlite:///PATH "
                     "(a PostgreSQL store would implement server.store.JobStore)")
