"""Worker processes for the backends' CPU half (decode + marker detection).

Why processes: marker detection is numpy/OpenCV with Python glue between the calls; twenty answers
arriving together kept two threads holding the GIL, and the event loop waited for it on every
request (GET p99 90-160 ms on 2 cores). In processes that work never touches the loop's GIL.
"""
from __future__ import annotations

import logging
import multiprocessing
import os
import signal
import threading
import time
from concurrent.futures import Executor, Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool

log = logging.getLogger(__name__)


def _init_worker() -> None:
    # Never outlive the server: a kill -9 leaves no one to shut the pool down. (PR_SET_PDEATHSIG
    # fires when the forking *thread* ends, and the pool may fork from any thread, so the worker
    # watches for being re-parented instead.) The server owns Ctrl-C: a worker ignores SIGINT.
    ppid = os.getppid()

    def orphan_watch() -> None:
        while True:
            time.sleep(0.5)
            if os.getppid() != ppid:
                os._exit(0)
    threading.Thread(target=orphan_watch, name="orphan-watch", daemon=True).start()
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # batch work: the server's own threads (the API, the store, the vehicle link) come first
    os.nice(5)
    import pipeline.localize.editors.base  # noqa: F401 - the imports a first job would pay


def _ready() -> int:
    return os.getpid()


class CpuProcesses(Executor):
    """A ProcessPoolExecutor (spawn: the server has threads, fork would copy their locks; forkserver
    outlived a kill -9 of the server) that builds itself again when a worker died (BrokenProcessPool),
    so one crash fails one job only."""

    def __init__(self, workers: int):
        self.workers = max(1, int(workers))
        self._lock = threading.Lock()
        self._pool = self._make()

    def _make(self) -> ProcessPoolExecutor:
        return ProcessPoolExecutor(max_workers=self.workers, mp_context=multiprocessing.get_context("spawn"),
                                   initializer=_init_worker)

    def warm(self) -> list[int]:
        """Start the pool now and let its workers pay their imports before the first job (the pool
        may serve these from fewer workers than it has; the rest start on demand)."""
        return [f.result(timeout=60) for f in [self.submit(_ready) for _ in range(self.workers)]]

    def submit(self, fn, /, *args, **kwargs) -> Future:
        with self._lock:
            try:
                return self._pool.submit(fn, *args, **kwargs)
            except BrokenProcessPool:
                log.warning("a CPU worker process died; starting the pool again")
                self._pool.shutdown(wait=False, cancel_futures=True)
                self._pool = self._make()
                return self._pool.submit(fn, *args, **kwargs)

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = True) -> None:
        with self._lock:
            self._pool.shutdown(wait=wait, cancel_futures=cancel_futures)
