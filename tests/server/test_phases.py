"""One table of phases and colours for the 3D view and the page."""
from __future__ import annotations

import re

from pipeline.trajectory import PHASES as PLANNER_PHASES
from server import phases
from server.view3d import COLOURS, PHASES


def test_the_view_draws_the_planners_phases_with_the_one_table():
    assert PHASES == PLANNER_PHASES and COLOURS is phases.COLOURS
    assert set(PHASES) <= set(COLOURS) and set(PHASES) <= set(phases.WIDTH_PX)   # + overlays ("unseen")


def test_hex_colours_for_the_page():
    assert [p["name"] for p in phases.phase_list()] == list(PLANNER_PHASES)
    cm = phases.colour_map()
    assert set(cm) == set(COLOURS) and all(re.fullmatch(r"#[0-9a-f]{6}", c) for c in cm.values())
    assert cm["release"] == "#eb00eb" and cm["retract"] == "#28c828"   # the 3D view's (the page had others)
