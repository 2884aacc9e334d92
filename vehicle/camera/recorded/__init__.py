"""Recorded camera sources: ROS 1 / ROS 2 bags and MCAP (rosbag.py), TUM RGB-D folders (tum.py),
matched and placed by base.take_frame; source.RecordedCamera puts one behind the CameraSource protocol."""
from .base import CapturedFrame, Recording, take_frame
from .errors import RecordingError
from .source import RecordedCamera, open_recording

__all__ = ["CapturedFrame", "Recording", "RecordedCamera", "RecordingError", "open_recording", "take_frame"]
