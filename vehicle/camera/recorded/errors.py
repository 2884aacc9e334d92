"""The one error a recording raises: what is missing or wrong, named so the user can fix it."""
from __future__ import annotations

from ..base import CameraError


class RecordingError(CameraError):
    """A recording that cannot give a frame; `reason` is one of REASONS (tests and the CLI key on it)."""

    REASONS = ("not_found", "unreadable", "truncated", "no_colour", "no_depth", "no_camera_info", "no_pose",
               "ambiguous_topic", "unknown_encoding", "size_mismatch", "pose_ends", "skew", "no_extrinsics")

    def __init__(self, reason: str, message: str):
        assert reason in self.REASONS, reason
        self.reason = reason
        super().__init__(f"{reason}: {message}")
