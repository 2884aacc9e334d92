"""The job lifecycle's table against the lifecycle as documented (docs/api.md, "The job
lifecycle"), written out here independently: a change to either shows up as a failure."""
from __future__ import annotations

import pytest

from server.lifecycle import ACTIONS, TRANSITIONS, JobState, allowed, allowed_actions, is_terminal

# (state, event) -> next state, from docs/api.md; every pair not listed must be refused
DOCUMENTED = {
    ("created", "localize"): "localizing",
    ("created", "override"): "planned",           # Click mode: the click is the localization
    ("created", "abort"): "aborted",
    ("localizing", "localized"): "planned",
    ("localizing", "override"): "planned",        # a click while the model thinks wins
    ("localizing", "fail"): "failed",
    ("localizing", "abort"): "aborted",
    ("localizing", "interrupt"): "interrupted",
    ("planned", "present"): "awaiting_confirmation",
    ("planned", "fail"): "failed",
    ("planned", "interrupt"): "interrupted",
    ("awaiting_confirmation", "confirm"): "executing",
    ("awaiting_confirmation", "override"): "planned",   # a new revision needs a new confirm
    ("awaiting_confirmation", "abort"): "aborted",
    ("executing", "finish"): "done",
    ("executing", "fail"): "failed",
    ("executing", "abort"): "aborted",
    ("executing", "interrupt"): "interrupted",
    ("failed", "override"): "planned",            # a click rescues a failed localization
    ("failed", "abort"): "aborted",
    ("interrupted", "override"): "planned",
    ("interrupted", "abort"): "aborted",
}
STATES = ["created", "localizing", "planned", "awaiting_confirmation", "executing", "done", "failed", "aborted",
          "interrupted"]
EVENTS = ["localize", "localized", "present", "override", "confirm", "finish", "fail", "abort", "interrupt", "create"]


def test_the_states_are_the_documented_ones():
    assert [str(s) for s in JobState] == STATES


@pytest.mark.parametrize("state", STATES)
@pytest.mark.parametrize("event", EVENTS)
def test_every_state_and_event_moves_as_documented(state, event):
    want = DOCUMENTED.get((state, event))
    got = allowed(state, event)
    assert (None if got is None else str(got)) == want


def test_the_table_holds_nothing_undocumented():
    assert {(str(s), e): str(t) for (s, e), t in TRANSITIONS.items()} == DOCUMENTED


def test_unknown_states_and_events_are_refused():
    assert allowed("busy", "abort") is None and allowed("created", "fly") is None
    assert allowed_actions("busy") == []


@pytest.mark.parametrize("state,actions", [
    ("created", ["override", "abort"]),
    ("localizing", ["override", "abort"]),
    ("planned", []),                               # planning is short: nothing to do but wait
    ("awaiting_confirmation", ["override", "confirm", "abort"]),
    ("executing", ["abort"]),                      # the abort goes through the executor
    ("done", []),
    ("failed", ["override", "abort"]),
    ("aborted", []),
    ("interrupted", ["override", "abort"]),
])
def test_allowed_actions_per_state(state, actions):
    assert allowed_actions(state) == actions
    assert all(a in ACTIONS for a in actions)


def test_terminal_states_are_done_and_aborted():
    assert [s for s in STATES if is_terminal(s)] == ["done", "aborted"]
