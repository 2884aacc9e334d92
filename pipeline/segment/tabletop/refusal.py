"""A step's refusal: the failure status and the message the user acts on."""
from __future__ import annotations

from typing import Any

from ...errors import Status


class Refusal(Exception):
    """Raised by a step; segment_tabletop returns it as a failure result (a status, never an error)."""

    def __init__(self, status: Status, message: str, **evidence: Any):
        super().__init__(message)
        self.status, self.message, self.evidence = status, message, evidence
