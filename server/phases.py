"""The trajectory's phases and the colour of every element of the 3D view: one table for the 3D
view and the page (which reads it from GET /api/v1/info), so the two never disagree.

The phase names and their order are the planner's (pipeline/trajectory.py); the colours are the
console's. Chosen apart from each other and from typical scene colours."""
from __future__ import annotations

from pipeline.trajectory import PHASES

# RGB uint8
COLOURS: dict[str, tuple[int, int, int]] = {
    "p_init": (255, 200, 0),       # amber: where the localizer pointed (P_init, object at X_init)
    "p_star": (0, 210, 255),       # cyan: where the object will be placed (P*, object at P*)
    "transit": (110, 90, 255),     # violet-blue (plain blue is a common object colour)
    "descent": (255, 110, 0),      # orange
    "release": (235, 0, 235),      # magenta (the release dwell and the release point)
    "retract": (40, 200, 40),      # green
    "vehicle": (60, 60, 70),
    "gripper": (255, 30, 30),
    "flown": (255, 255, 255),
    "click": (255, 255, 255),
    "frustum": (30, 30, 30),
    "fence": (200, 200, 0),        # olive-yellow: the vehicle profile's geofence
    "unseen": (255, 42, 110),      # crimson: a stretch of the transit through space the camera did not see free
    "seen": (0, 230, 120),         # spring green: where the check after the flight saw the placed object
}
# Line widths in screen pixels (independent of zoom).
WIDTH_PX: dict[str, float] = {"transit": 5.0, "descent": 6.0, "release": 6.0, "retract": 4.0, "unseen": 11.0}


def hex_colour(rgb: tuple[int, int, int]) -> str:
    return "#{:02x}{:02x}{:02x}".format(*rgb)


def phase_list() -> list[dict[str, str]]:
    """[{"name": "transit", "colour": "#6e5aff"}, ...] in trajectory order."""
    return [{"name": p, "colour": hex_colour(COLOURS[p])} for p in PHASES]


def colour_map() -> dict[str, str]:
    """Every 3D-view element's colour as #rrggbb."""
    return {k: hex_colour(v) for k, v in COLOURS.items()}
