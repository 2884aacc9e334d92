"""The SQLite store on a real file: compare-and-set transitions (two writers racing on the same
expected state: exactly one wins), refusals from a wrong state, and writes surviving a reopen."""
from __future__ import annotations

import asyncio
import sqlite3
import threading

import pytest

from server.store import AsyncStore, SQLiteStore, StaleState, open_store


def new_job(job_id: str = "j1", state: str = "awaiting_confirmation") -> dict:
    return {"id": job_id, "state": state, "scene_id": "demo-sample", "instruction": "place it", "message": "created"}


@pytest.fixture
def db_path(tmp_path):
    return tmp_path / "console.db"


def test_transition_moves_records_and_merges(db_path):
    st = SQLiteStore(db_path)
    st.create_job(new_job(), None)
    job = st.transition("j1", "awaiting_confirmation", "executing", "confirm", "revision 1 confirmed",
                        {"message": "flying"}, revision=1, durable=True)
    assert (job["state"], job["revision"], job["message"], job["instruction"]) == ("executing", 1, "flying", "place it")
    hist = st.transitions("j1")
    assert [(h["from_state"], h["to_state"], h["event"]) for h in hist] == [
        (None, "awaiting_confirmation", "create"), ("awaiting_confirmation", "executing", "confirm")]
    st.close()


def test_a_transition_from_the_wrong_state_is_refused_and_changes_nothing(db_path):
    st = SQLiteStore(db_path)
    st.create_job(new_job(state="failed"), None)
    with pytest.raises(StaleState) as e:
        st.transition("j1", "awaiting_confirmation", "executing", "confirm", "", {"message": "flying"})
    assert e.value.current == "failed"
    job = st.get_job("j1")
    assert job["state"] == "failed" and job["message"] == "created" and len(st.transitions("j1")) == 1
    with pytest.raises(KeyError):
        st.transition("nope", "created", "localizing", "localize", "", {})
    st.close()


def test_two_writers_racing_on_the_same_expected_state_one_wins(db_path):
    """Two connections (two processes would do the same) released together: the compare-and-set
    lets exactly one of them move the job; the other sees the state the winner left."""
    SQLiteStore(db_path).create_job(new_job(), None)
    stores = [SQLiteStore(db_path), SQLiteStore(db_path)]
    start = threading.Barrier(2)
    won, lost = [], []

    def writer(i: int) -> None:
        start.wait()
        try:
            stores[i].transition("j1", "awaiting_confirmation", "executing" if i == 0 else "aborted",
                                 "confirm" if i == 0 else "abort", f"writer {i}", {"by": i}, durable=True)
            won.append(i)
        except StaleState as e:
            lost.append((i, e.current))

    reset = sqlite3.connect(str(db_path), isolation_level=None)
    for _ in range(20):   # many rounds: the interleaving differs between them
        reset.execute("UPDATE jobs SET state = 'awaiting_confirmation' WHERE id = 'j1'")
        won.clear()
        lost.clear()
        ts = [threading.Thread(target=writer, args=(i,)) for i in range(2)]
        [t.start() for t in ts]
        [t.join() for t in ts]
        assert len(won) == 1 and len(lost) == 1
        winner = won[0]
        assert lost[0][1] == ("executing" if winner == 0 else "aborted")
        job = stores[1 - winner].get_job("j1")
        assert job["state"] == lost[0][1] and job["by"] == winner
    reset.close()
    for s in stores:
        s.close()


def test_durable_and_normal_writes_survive_reopening(db_path):
    st = SQLiteStore(db_path)
    st.create_job(new_job(), "key-1")
    st.transition("j1", "awaiting_confirmation", "executing", "confirm", "", {"execution": {"revision": 1}},
                  revision=1, durable=True)
    st.add_revision("j1", 1, "click", {"pixel": [1.0, 2.0], "status": "ok", "message": "", "made_by": {"via": "api"}})
    ev = st.add_event("j1", "state", {"to": "executing"})
    st.db.close()   # no checkpoint, no close(): what a crash leaves (the WAL holds the commits)
    again = open_store(f"sqlite:///{db_path}")
    job = again.get_job("j1")
    assert (job["state"], job["revision"], job["execution"]) == ("executing", 1, {"revision": 1})
    assert again.get_job_by_key("key-1")["id"] == "j1"
    assert again.list_revisions("j1")[0]["pixel"] == [1.0, 2.0]
    assert [e["id"] for e in again.events_after("j1", 0)] == [ev]
    assert again.db.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    again.close()


def test_a_second_job_with_the_same_idempotency_key_is_refused(db_path):
    st = SQLiteStore(db_path)
    st.create_job(new_job("a"), "k")
    with pytest.raises(sqlite3.IntegrityError):
        st.create_job(new_job("b"), "k")
    assert st.get_job("b") is None
    st.close()


def test_async_store_serialises_racing_coroutines(db_path):
    """Through AsyncStore (the console's one connection): two coroutines confirming and aborting
    the same awaiting job at once - one move happens, the other is told the state it found."""
    store = AsyncStore(SQLiteStore(db_path))

    async def main():
        await store.create_job(new_job(), None)
        return await asyncio.gather(
            store.transition("j1", "awaiting_confirmation", "executing", "confirm", "", {}),
            store.transition("j1", "awaiting_confirmation", "aborted", "abort", "", {}), return_exceptions=True)

    try:
        a, b = asyncio.run(main())
        outcomes = sorted(type(x).__name__ for x in (a, b))
        assert outcomes == ["StaleState", "dict"]
        moved = a if isinstance(a, dict) else b
        stale = b if isinstance(a, dict) else a
        assert stale.current == moved["state"]
        assert asyncio.run(store.get_job("j1"))["state"] == moved["state"]
    finally:
        store.close()


def test_open_store_refuses_unknown_schemes(tmp_path):
    with pytest.raises(ValueError, match="postgres"):
        open_store("postgres://localhost/db")
