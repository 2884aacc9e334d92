"""The vehicle's camera: sources of timestamped RGB-D frames (base.py, sim.py) and the frame -> scene
step through the vehicle's own pose stream (pose_buffer.py, scene.py). Importing it registers the
camera sources (kind "camera")."""
from . import registry  # noqa: F401 - registers the sources
