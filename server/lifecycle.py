"""The job lifecycle as one table: states, the events that move a job, and what an operator may
do in each state. `allowed_actions` for the page, the API's 409s and the engine's own moves all
read TRANSITIONS; nothing else decides whether a job may move.

    created --localize--> localizing --localized--> planned --present--> awaiting_confirmation
       |                      |   \\--fail--> failed            \\--fail--> failed        |
       |--override--> planned  \\--override--> planned                                   |--confirm--> executing
                                                                                          |--override--> planned
    executing --finish--> done | --fail--> failed | --abort--> aborted
    failed / interrupted --override--> planned (a click rescues a failed localization; a new
    plan revision always needs a new confirm); any resting state --abort--> aborted;
    localizing / planned / executing --interrupt--> interrupted (server restart; never resumed).
"""
from __future__ import annotations

from enum import Enum


class JobState(str, Enum):
    CREATED = "created"
    LOCALIZING = "localizing"
    PLANNED = "planned"
    AWAITING_CONFIRMATION = "awaiting_confirmation"
    EXECUTING = "executing"
    DONE = "done"
    FAILED = "failed"
    ABORTED = "aborted"
    INTERRUPTED = "interrupted"

    def __str__(self) -> str:
        return self.value


S = JobState
TRANSITIONS: dict[tuple[JobState, str], JobState] = {
    (S.CREATED, "localize"): S.LOCALIZING,
    (S.CREATED, "override"): S.PLANNED,
    (S.CREATED, "abort"): S.ABORTED,
    (S.LOCALIZING, "localized"): S.PLANNED,
    (S.LOCALIZING, "override"): S.PLANNED,       # a click while the model thinks: the click wins
    (S.LOCALIZING, "fail"): S.FAILED,
    (S.LOCALIZING, "abort"): S.ABORTED,
    (S.LOCALIZING, "interrupt"): S.INTERRUPTED,
    (S.PLANNED, "present"): S.AWAITING_CONFIRMATION,
    (S.PLANNED, "fail"): S.FAILED,
    (S.PLANNED, "interrupt"): S.INTERRUPTED,
    (S.AWAITING_CONFIRMATION, "override"): S.PLANNED,
    (S.AWAITING_CONFIRMATION, "confirm"): S.EXECUTING,
    (S.AWAITING_CONFIRMATION, "abort"): S.ABORTED,
    (S.EXECUTING, "finish"): S.DONE,
    (S.EXECUTING, "fail"): S.FAILED,
    (S.EXECUTING, "abort"): S.ABORTED,
    (S.EXECUTING, "interrupt"): S.INTERRUPTED,
    (S.FAILED, "override"): S.PLANNED,
    (S.FAILED, "abort"): S.ABORTED,
    (S.INTERRUPTED, "override"): S.PLANNED,
    (S.INTERRUPTED, "abort"): S.ABORTED,
}
# the operator-facing actions (the rest are the engine's own moves)
ACTIONS = ("override", "confirm", "abort")
FINAL_STATES = frozenset({S.DONE, S.ABORTED})          # nothing more can happen to the job
ACTIVE_STATES = frozenset({S.LOCALIZING, S.PLANNED, S.EXECUTING})   # work in flight: interrupted by a restart
EXECUTION_FINAL = {"done": "finish", "aborted": "abort"}   # executor status -> event (anything else: fail)
DURABLE_EVENTS = frozenset({"confirm", "finish", "fail", "abort", "interrupt"})   # fsync'd (synchronous=FULL)


def allowed(state: str, event: str) -> JobState | None:
    """The state `event` moves a job in `state` to, or None when the table has no such move."""
    try:
        return TRANSITIONS.get((JobState(state), event))
    except ValueError:
        return None


def allowed_actions(state: str) -> list[str]:
    acts = [a for a in ACTIONS if allowed(state, a) is not None]
    if state == S.EXECUTING:
        acts.append("abort")  # aborting a flight goes through the executor; the outcome moves the job
    return sorted(set(acts), key=ACTIONS.index)


def is_terminal(state: str) -> bool:
    return state in FINAL_STATES
