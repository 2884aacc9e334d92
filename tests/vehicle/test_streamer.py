"""vehicle/streamer.py on its own: the deadline rule, what each send carries, stop. No vehicle."""
from __future__ import annotations

import math
import threading
import time
import types

import numpy as np
import pytest

from vehicle import streamer as streamer_mod
from vehicle.setpoints import yaw_code
from vehicle.streamer import YAW_CODE_STEP_DEG, YAW_CODES, SetpointStreamer, next_deadline


class Recorder:
    """A send path that records (seq, position) and can fail on chosen calls."""

    def __init__(self, fail_calls=()):
        self.calls: list[tuple[int, np.ndarray]] = []
        self.fail_calls = set(fail_calls)
        self.n = 0
        self.lock = threading.Lock()

    def __call__(self, p, v, seq, a):
        with self.lock:
            self.n += 1
            if self.n in self.fail_calls:
                raise RuntimeError("link hiccup")
            self.calls.append((seq, np.array(p)))


def wait_for(cond, timeout_s: float = 10.0) -> None:
    """Poll until cond() (a correctness wait, not a timing bound)."""
    t_end = time.monotonic() + timeout_s
    while not cond():
        assert time.monotonic() < t_end, "condition never met"
        time.sleep(0.01)


def test_deadlines_are_absolute_multiples_of_the_period():
    # on time: the k-th tick is t0 + k * period, however many ticks came before (no drift)
    assert next_deadline(100.0, 0.05, 1, 100.01) == (1, pytest.approx(100.05))
    k, t = next_deadline(100.0, 0.05, 1000, 149.99)
    assert k == 1000 and t == pytest.approx(150.0, abs=1e-9)


def test_an_overrun_skips_the_missed_ticks_instead_of_bursting():
    # tick 3 was due at 100.15; the loop comes back at 100.27 (ticks 3, 4, 5 missed)
    k, t = next_deadline(100.0, 0.05, 3, 100.27)
    assert k == 6 and t == pytest.approx(100.30)
    assert t > 100.27  # never a deadline in the past, so never two sends back to back


def test_first_setpoint_goes_out_in_start_before_the_thread_runs():
    rec = Recorder()
    st = SetpointStreamer(rec, 20.0, (1.0, 2.0, 3.0), realtime=False)
    try:
        st.start()
        assert rec.calls and rec.calls[0][0] == 0
        assert rec.calls[0][1] == pytest.approx([1.0, 2.0, 3.0])
    finally:
        st.stop()


def test_sequence_numbers_count_the_setpoints_that_went_out():
    rec = Recorder(fail_calls={3})  # the third call fails: its number is used again by the next one
    st = SetpointStreamer(rec, 50.0, (0.0, 0.0, 1.0), realtime=False).start()
    try:
        wait_for(lambda: len(rec.calls) >= 12)
    finally:
        st.stop()
    seqs = [s for s, _ in rec.calls]
    assert seqs == list(range(len(seqs)))
    assert len(st.errors) == 1 and "link hiccup" in st.errors[0]
    assert len(st.send_times) == len(seqs)
    assert all(b >= a for a, b in zip(st.send_times, st.send_times[1:]))  # one monotonic clock


def test_yaw_codes_round_trip_and_foreign_yaws_are_not_ours():
    for seq in range(3 * YAW_CODES):
        assert yaw_code(math.radians((seq % YAW_CODES) * YAW_CODE_STEP_DEG)) == seq % YAW_CODES
    assert yaw_code(math.radians(0.5)) is None          # PX4's own setpoint (e.g. its takeoff yaw)
    assert yaw_code(math.radians(0.015)) is None        # between two codes
    assert yaw_code(float("nan")) is None and yaw_code(None) is None


def test_stop_ends_the_sends():
    rec = Recorder()
    st = SetpointStreamer(rec, 50.0, (0.0, 0.0, 1.0), realtime=False).start()
    wait_for(lambda: len(rec.calls) >= 3)
    st.stop()
    n = len(rec.calls)
    time.sleep(0.2)  # ten periods
    assert len(rec.calls) == n
    assert not st._thread.is_alive()


def test_target_is_extrapolated_along_its_velocity_to_the_send_instant(monkeypatch):
    clock = types.SimpleNamespace(t=10.0)
    monkeypatch.setattr(streamer_mod, "time", types.SimpleNamespace(monotonic=lambda: clock.t))
    st = SetpointStreamer(lambda *a: None, 20.0, (0.0, 0.0, 0.0), max_extrapolation_s=0.2)  # not started
    st.set_target((1.0, 0.0, 2.0), (0.5, 0.0, -0.25))
    clock.t += 0.1
    p, v, a = st.target_now()
    assert p == pytest.approx([1.05, 0.0, 1.975]) and v == pytest.approx([0.5, 0.0, -0.25]) and a is None
    clock.t += 5.0  # a stale target is not flown away along its velocity: capped at max_extrapolation_s
    p, _, _ = st.target_now()
    assert p == pytest.approx([1.1, 0.0, 1.95])
