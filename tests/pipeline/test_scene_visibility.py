"""The scene model knows what the camera has not seen: generated scenes where "highest observed z per
cell" takes hidden space for free, judged by python-fcl on the scenes' true meshes."""
import fcl
import numpy as np
import pytest

from pipeline.bench.render import SceneRenderer, box
from pipeline.bench.shapes import table
from pipeline.errors import Status, StageFailure
from pipeline.geometry import CameraIntrinsics, RGBDFrame, look_at, project_world
from pipeline.ground import ground_pixel
from pipeline.objects import object_geometry
from pipeline.refine import RefineConfig, refine
from pipeline.scene_model import build_scene_model
from pipeline.bench.render import open_bin
from .helpers import fcl_objects

BATTERY = (0.05, 0.08, 0.035)   # the sample task's held object (x, y, z)
TABLE_Z = 0.75
FLOOR = box("floor", (-3, -3, -0.02), (4, 3, 0.0), (0.45, 0.45, 0.47))
WALL = box("wall", (2.6, -3, 0.0), (2.65, 3, 2.6), (0.8, 0.8, 0.75))   # a room's back wall


def _render(parts, eye, target, zero_depth_parts=()):
    intr = CameraIntrinsics(fx=576, fy=576, cx=319.5, cy=239.5, width=640, height=480)
    T = look_at(eye=eye, target=target)
    r = SceneRenderer(parts).render(intr, T)
    depth = r.depth_m.copy()
    for name in zero_depth_parts:   # a dark board that returns no depth
        depth[r.part_id == next(i for i, p in enumerate(parts) if p.name == name)] = 0.0
    return RGBDFrame(r.color, depth, intr, T, name="scene")


def _hits(objs, centre, size):
    b = fcl.CollisionObject(fcl.Box(*size), fcl.Transform(np.asarray(centre, float)))
    return any(fcl.collide(b, o, fcl.CollisionRequest(), fcl.CollisionResult()) for o in objs)


def judge(objs, p_star, column_m=0.5, shrink=0.002):
    """Why a pose is not a placement (None = it is): the object collides, the column a top-down
    descent sweeps is blocked, or it does not rest on anything (python-fcl, true meshes)."""
    sx, sy, sz = (s - 2 * shrink for s in BATTERY)
    p = np.asarray(p_star, float)
    if _hits(objs, p + [0, 0, BATTERY[2] / 2 + shrink], (sx, sy, sz)):
        return "collides"
    if _hits(objs, p + [0, 0, BATTERY[2] + shrink + column_m / 2], (sx, sy, column_m)):
        return "descent column blocked"
    if not _hits(objs, p + [0, 0, -0.006], (sx, sy, 0.012)):
        return "nothing under it"
    return None


def _p_init(frame, p_world):
    uv, _ = project_world(np.asarray(p_world, float), frame.intrinsics, frame.T_world_cam)
    return ground_pixel(frame, (uv[0, 0], uv[0, 1])).p_init_world


@pytest.fixture(scope="module")
def battery(sample_task):
    return object_geometry(sample_task.object)


def _outcome(og, frame, p_init, objs, **cfg):
    try:
        r = refine(og, p_init, build_scene_model(frame), RefineConfig(**cfg))
    except StageFailure as e:
        return None, e
    return r, judge(objs, r.p_star_world)


def test_floor_seen_under_a_table_edge_is_not_taken_for_the_hidden_table_top(battery):
    """The issue's desk: a pocket of boxes on a thin table top hides the table behind it, while a
    low camera sees the floor under the table through the gap below its front edge - at the same
    x-y. The marker is in the pocket (too narrow for the object)."""
    parts = [FLOOR, *table("desk", (1.5, 0.0), (1.0, 1.2), TABLE_Z, (0.62, 0.47, 0.3), top_thickness=0.03)]
    parts += [box("box_a", (1.05, -0.15, TABLE_Z), (1.30, -0.03, TABLE_Z + 0.2), (0.2, 0.3, 0.7)),
              box("box_b", (1.05, 0.03, TABLE_Z), (1.30, 0.15, TABLE_Z + 0.2), (0.2, 0.3, 0.7)),
              box("box_d", (1.26, -0.03, TABLE_Z), (1.30, 0.03, TABLE_Z + 0.2), (0.2, 0.3, 0.7))]
    frame = _render(parts, eye=(0.35, 0.0, 1.15), target=(1.25, 0.0, 0.6))
    objs = fcl_objects(parts)
    hm = build_scene_model(frame)
    # the set-up really is the trap: behind the pocket the map reads the floor, 75 cm down
    ix, iy = hm.cell_of(1.38, 0.0)
    assert hm.height[iy, ix] < 0.05, "the camera should see the floor under the table behind the pocket"
    assert hm.unknown[iy, ix]
    p_init = _p_init(frame, (1.20, 0.0, TABLE_Z))
    assert p_init[2] == pytest.approx(TABLE_Z, abs=0.01)
    # control: without visibility the old answer is a spot on the floor under the table
    old, why_old = _outcome(battery, frame, p_init, objs, visibility=False, search_radius_m=0.15)
    assert old is None or why_old is not None
    r, why = _outcome(battery, frame, p_init, objs)
    if r is None:
        assert why.status == Status.NO_COLLISION_FREE_POINT
        assert "could not see" in why.message and "below" in why.message, why.message
    else:
        assert why is None, f"accepted pose {r.p_star_world} is no placement: {why}"
        assert r.p_star_world[2] == pytest.approx(TABLE_Z, abs=0.01)


def test_dark_shelf_board_above_a_free_looking_spot(battery):
    """A shelf board that returns no depth (black, textureless) above the table: the table under it
    is seen through the gap, so the height map says the column is free; the camera never saw it.
    (The room's wall behind it matters: a region without readings that reaches the image border is
    taken as beyond the camera's range, i.e. free.)"""
    parts = [FLOOR, WALL, *table("desk", (1.5, 0.0), (1.0, 1.2), TABLE_Z, (0.62, 0.47, 0.3))]
    parts += [box("board", (1.30, -0.20, TABLE_Z + 0.20), (1.65, 0.20, TABLE_Z + 0.22), (0.05, 0.05, 0.05)),
              box("post0", (1.62, -0.20, TABLE_Z), (1.65, -0.17, TABLE_Z + 0.20), (0.05, 0.05, 0.05)),
              box("post1", (1.62, 0.17, TABLE_Z), (1.65, 0.20, TABLE_Z + 0.20), (0.05, 0.05, 0.05))]
    frame = _render(parts, eye=(0.45, 0.0, 1.35), target=(1.45, 0.0, 0.7), zero_depth_parts=("board",))
    objs = fcl_objects(parts)
    hm = build_scene_model(frame)
    ix, iy = hm.cell_of(1.45, 0.0)
    assert hm.height[iy, ix] == pytest.approx(TABLE_Z, abs=0.01), "the table under the board is seen"
    p_init = _p_init(frame, (1.45, 0.0, TABLE_Z))
    old, why_old = _outcome(battery, frame, p_init, objs, visibility=False)
    assert old is not None and not old.searched and why_old == "descent column blocked"   # the trap
    r, why = _outcome(battery, frame, p_init, objs)
    if r is None:
        assert why.status == Status.NO_COLLISION_FREE_POINT, why.message
    else:
        assert why is None, f"accepted pose {r.p_star_world} is no placement: {why}"
        assert r.searched


def test_object_hiding_part_of_a_tray(battery):
    """A tall box in front of a tray hides its near part, and a block lies in the hidden part. The
    marker is on the seen tray floor next to it: the hidden cells are no support and no free space."""
    parts = [FLOOR, *table("desk", (1.5, 0.0), (1.0, 1.2), TABLE_Z, (0.62, 0.47, 0.3))]
    parts += open_bin("tray", (1.55, 0.0), TABLE_Z, (0.30, 0.30), 0.04, 0.01, (0.15, 0.3, 0.8))
    parts += [box("tall_box", (1.28, -0.16, TABLE_Z), (1.36, -0.02, TABLE_Z + 0.30), (0.8, 0.5, 0.2)),
              box("block", (1.43, -0.07, TABLE_Z + 0.01), (1.48, -0.015, TABLE_Z + 0.05), (0.3, 0.6, 0.3))]
    frame = _render(parts, eye=(0.75, -0.05, 1.45), target=(1.6, 0.0, 0.7))
    objs = fcl_objects(parts)
    hm = build_scene_model(frame)
    ix, iy = hm.cell_of(1.455, -0.04)
    assert np.isnan(hm.height[iy, ix]) or hm.height[iy, ix] < TABLE_Z + 0.03, "the block must be hidden"
    floor_z = TABLE_Z + 0.01
    p_init = _p_init(frame, (1.465, 0.012, floor_z))
    assert p_init[2] == pytest.approx(floor_z, abs=0.01)
    old, why_old = _outcome(battery, frame, p_init, objs, visibility=False)
    assert old is not None and why_old == "collides"      # the trap: placed on the hidden block
    r, why = _outcome(battery, frame, p_init, objs)
    if r is None:
        assert why.status == Status.NO_COLLISION_FREE_POINT, why.message
    else:
        assert why is None, f"accepted pose {r.p_star_world} is no placement: {why}"
        assert r.p_star_world[2] == pytest.approx(floor_z, abs=0.01)


def test_seen_surfaces_stay_placeable(sample_task, battery):
    """The visibility test does not invent obstacles on surfaces the camera sees: every marker on
    the sample's open table and bin floor is placed where it was (same as without visibility)."""
    hm = build_scene_model(sample_task.scene)
    for p in [(1.55, 0.28, 0.762), (1.55, -0.05, 0.75), (1.3, 0.3, 0.75), (1.85, -0.4, 0.75)]:
        p_init = _p_init(sample_task.scene, p)
        try:
            r = refine(battery, p_init, hm)
        except StageFailure as e:
            raise AssertionError(f"{p}: {e}")
        assert not r.searched, (p, r.message)


def test_unknown_mask_marks_shadows_behind_objects(sample_task):
    hm = build_scene_model(sample_task.scene)
    unk = hm.unknown
    assert unk.shape == hm.height.shape and unk.dtype == bool
    # behind the red bin's far wall (seen from x=0.75) the table is in the wall's shadow
    ix, iy = hm.cell_of(1.73, 0.28)
    assert unk[iy, ix]
    # the open table in front of the bin is seen, and so is the space above it
    ix, iy = hm.cell_of(1.3, 0.0)
    assert not unk[iy, ix]


def _panel_scene(bottom_z):
    """A panel on two legs stands between the camera and a spot on the table (a monitor, a drill's
    head): it hides a band of the spot's column; below the band the camera sees the table."""
    parts = [FLOOR, *table("desk", (1.5, 0.0), (1.0, 1.2), TABLE_Z, (0.62, 0.47, 0.3))]
    parts += [box("panel", (1.30, -0.15, TABLE_Z + bottom_z), (1.32, 0.15, TABLE_Z + bottom_z + 0.20), (0.1, 0.1, 0.1)),
              box("leg0", (1.30, -0.15, TABLE_Z), (1.32, -0.13, TABLE_Z + bottom_z), (0.1, 0.1, 0.1)),
              box("leg1", (1.30, 0.13, TABLE_Z), (1.32, 0.15, TABLE_Z + bottom_z), (0.1, 0.1, 0.1))]
    frame = _render(parts, eye=(0.75, 0.0, 1.45), target=(1.6, 0.0, 0.7))
    return frame, fcl_objects(parts)


def test_surface_seen_in_part_behind_a_panel_is_placed(battery):
    """Deliver 4 of #21: the table at the spot and the space up to the object's top are seen free,
    the column above is hidden behind the panel in front: placed at the marker, and the message
    says the surface was seen only in part. Without the occluded-band rule it is shoved aside."""
    frame, objs = _panel_scene(0.18)
    p_init = _p_init(frame, (1.45, 0.0, TABLE_Z))
    old, _ = _outcome(battery, frame, p_init, objs, occluded_band=False)
    assert old is None or old.searched, "the set-up must hide part of the column"
    r, e = _outcome(battery, frame, p_init, objs)
    assert r is not None, e.message
    # the judge's support box ends at P*; the float32 depth puts P* 2e-8 m into the table top
    why = judge(objs, r.p_star_world + [0, 0, 1e-4])
    assert why is None, f"accepted pose {r.p_star_world} is no placement: {why}"
    assert not r.searched and "seen only in part" in r.message, r.message


def test_band_reaching_below_the_object_top_is_still_an_obstacle(battery):
    """The same panel lower: the hidden band comes down to the object's own height above the spot,
    where something standing on the (hidden) table could be - not placed at the marker."""
    frame, objs = _panel_scene(0.07)
    p_init = _p_init(frame, (1.45, 0.0, TABLE_Z))
    r, why = _outcome(battery, frame, p_init, objs)
    if r is None:
        assert why.status == Status.NO_COLLISION_FREE_POINT, why.message
    else:
        assert why is None, f"accepted pose {r.p_star_world} is no placement: {why}"
        assert r.searched, r.message



def test_surface_far_from_a_noisy_sensor_stays_placeable():
    """A generated task seen by the Kinect-like scene camera (bench generate --sensor kinect, task 24:
    sigma ~ z^2, 1/8-px disparity steps, a steep view): the space 3 cm above the table is within the
    sensor's noise of the table's own readings, so it is not seen free; the exemption above each
    surface widens with the sensor's noise band there, and the marker is placed at the ground truth
    (before: "lifted out of space the camera did not see", no_collision_free_point)."""
    from pipeline.bench.generate import GenConfig, generate_task
    from pipeline.place import place_task
    task = generate_task(24, 0, "direct_surface", GenConfig(sensor="kinect"))
    assert task.sensor == "kinect"
    res = place_task(task, pixel=tuple(task.ground_truth["pixel"]))
    assert res.status == Status.OK, res.message
    assert np.linalg.norm(res.p_star_world - task.p_gt_world) < 0.05
    assert res.scene_model.surface_band_m(res.p_init_world) > 0.03     # wider than the 3 cm default
