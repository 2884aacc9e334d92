"""The real-depth benchmark (issue #21) and the sensor model, on the real frames of
../shared/data/rgbd-real (skipped with a reason when they are absent)."""
import json

import numpy as np
import pytest

from pipeline.bench.real import (CATEGORIES, OPEN_CATEGORIES, load_real_frame, load_targets, make_task, run_real_benchmark,
                                 summarize_real)
from pipeline.errors import InputError
from pipeline.geometry import CameraIntrinsics
from pipeline.scene_model import SENSORS, free_space_depth, sensor_model


def test_targets_file_labels_every_category():
    doc = load_targets()
    cats = [t["category"] for t in doc["targets"]]
    assert len(cats) >= 60
    assert set(cats) == set(CATEGORIES)
    assert len({t["id"] for t in doc["targets"]}) == len(cats)
    assert all(doc["frames"][f]["sensor"] in SENSORS for f in doc["frames"])


def test_every_target_sees_its_ground_truth_surface(rgbd_real):
    doc = load_targets()
    frames = {}
    for t in doc["targets"]:
        if t["frame"] not in frames:
            frames[t["frame"]] = load_real_frame(rgbd_real, t["frame"], doc["frames"][t["frame"]])
        task = make_task(frames[t["frame"]], t, None)
        fit = task.ground_truth["fit"]
        assert fit["n_readings"] >= 20 and fit["residual_mm"] < 5, (t["id"], fit)
        if t["gt"]["kind"] == "table_plane":
            assert abs(task.p_gt_world[2]) < 0.02, t["id"]     # on the fitted table plane (z = 0)


def test_open_surface_placements_stay_at_the_marker(rgbd_real):
    """The issue's bug: on open table the visibility model shoved the object 2-10 cm sideways
    (thin depth holes behind the descent column read as unseen surfaces)."""
    rows = run_real_benchmark(rgbd_real, methods=("pixel",))
    open_rows = [r for r in rows if r["category"] in OPEN_CATEGORIES]
    within = [r for r in open_rows if r["shift_cm"] is not None and r["shift_cm"] <= 1.0]
    assert len(within) >= 0.95 * len(open_rows), [(r["id"], r["shift_cm"], r["message"]) for r in open_rows
                                                   if r not in within]
    placed = [r["pe_cm"] for r in rows if r["status"] == "ok"]
    assert np.mean(placed) <= 1.5


def test_every_category_is_placed_right_and_what_the_vehicle_refuses_is_counted_apart(rgbd_real):
    s = summarize_real(run_real_benchmark(rgbd_real, methods=("pixel",)))["pixel"]["categories"]
    assert all(s[c]["ps"] >= 90.0 for c in CATEGORIES), {c: s[c]["ps"] for c in CATEGORIES}
    assert s["all"]["pe_mean_cm"] <= 1.0
    # the refusals are the body clearance only, and they are not hidden: flyable <= placed
    assert set(s["all"]["statuses"]) <= {"ok", "plan_failed"}
    assert s["all"]["ps_flyable"] == pytest.approx(100.0 * s["all"]["statuses"]["ok"] / s["all"]["n"], abs=0.1)


def test_the_real_summary_scores_the_placement_point_and_the_flyable_plan_apart():
    def row(i, status, pe):
        return {"id": str(i), "category": "open_table", "method": "m", "status": status, "pe_cm": pe,
                "shift_cm": None if pe is None else 0.0}
    rows = [row(0, "ok", 1.0), row(1, "plan_failed", 2.0), row(2, "ok", 6.0), row(3, "no_depth", None)]
    c = summarize_real(rows)["m"]["categories"]["open_table"]
    assert (c["ps"], c["ps_flyable"], c["n_placed"]) == (50.0, 25.0, 3)
    assert c["pe_mean_cm"] == 3.0
    assert c["statuses"] == {"no_depth": 1, "ok": 2, "plan_failed": 1}


def test_unknown_sensor_is_refused_with_the_known_names(tmp_path, sample_task):
    from pipeline.task import load_task, save_task
    save_task(sample_task, tmp_path / "t")
    doc = json.loads((tmp_path / "t" / "task.json").read_text())
    doc["scene"]["sensor"] = "lidar9000"
    (tmp_path / "t" / "task.json").write_text(json.dumps(doc))
    with pytest.raises(InputError, match="kinect"):
        load_task(tmp_path / "t")
    doc["scene"]["sensor"] = "kinect"
    (tmp_path / "t" / "task.json").write_text(json.dumps(doc))
    assert load_task(tmp_path / "t").sensor == "kinect"
    with pytest.raises(InputError):
        sensor_model("nope")


def test_thin_holes_take_their_rim_and_wide_ones_stay_unseen():
    intr = CameraIntrinsics(500, 500, 319.5, 239.5, 640, 480)
    depth = np.full((480, 640), 2.0, np.float32)
    depth[100:300, 200:206] = 0          # a 6 px band: a projector shadow beside an edge
    depth[100:300, 400:480] = 0          # an 80 px wide patch: a surface that returned nothing
    depth[200:300, 300:340] = 1.5        # something nearer beside the band's rim does not matter here
    valid = depth > 0
    _, d_old = free_space_depth(depth, valid, intr, 640)
    _, d_new = free_space_depth(depth, valid, intr, 640, thin_px=sensor_model("kinect").hole_thin_px)
    assert np.isnan(d_old[200, 203]) and d_new[200, 203] == pytest.approx(2.0)
    assert np.isnan(d_new[200, 440])     # a wide hole is still unseen (the dark shelf board)


def test_noise_margin_grows_with_range_squared():
    k = sensor_model("kinect")
    assert k.sigma_m(2.0) / k.sigma_m(1.0) == pytest.approx((k.sigma0_m + 4 * k.sigma_z2) / (k.sigma0_m + k.sigma_z2))
    assert k.sigma_m(1.0) > sensor_model("zed").sigma_m(1.0)


def test_a_baseline_shadow_takes_the_near_reading_and_other_holes_stay_unseen():
    """Along an image row, a hole between a near edge (1 m) and the far surface it shadows (2 m) is
    f B (1/1 - 1/2) = 18.75 px wide for a 7.5 cm baseline at f = 500 px: it takes the near reading.
    The same hole between two readings at one depth (a black board on the wall), or one three times
    the shadow's width beside the same edge, is a surface that returned nothing: unseen."""
    intr = CameraIntrinsics(500, 500, 319.5, 239.5, 640, 480)
    depth = np.full((480, 640), 2.0, np.float32)
    depth[100:420, 300:340] = 1.0        # a near box
    depth[100:200, 282:300] = 0          # 18 px: its shadow on the wall
    depth[250:420, 240:300] = 0          # 60 px beside the same box: too wide for a shadow
    depth[100:200, 450:468] = 0          # 18 px on the wall, nothing nearer beside it
    valid = depth > 0
    kinect = sensor_model("kinect")
    _, d = free_space_depth(depth, valid, intr, 640, thin_px=kinect.hole_thin_px, sensor=kinect)
    assert d[150, 290] == pytest.approx(1.0)
    assert np.isnan(d[300, 270]) and np.isnan(d[150, 459])
    _, d_no_rule = free_space_depth(depth, valid, intr, 640, thin_px=kinect.hole_thin_px)
    assert np.isnan(d_no_rule[150, 290])


def test_the_shadow_beside_a_desk_edge_is_not_an_obstacle_over_the_spot_next_to_it(rgbd_real):
    """next_to_object-09 and container-02 (YCB-Video frames 4 and 3: the sensor's shadow between the
    desk's far edge and the carpet or the chair, 30-40 px): with the shadow rule the columns over
    the spots are free higher up and both stay within 5 cm of the marker (without it: moved 5.0 and
    5.8 cm, misses, the shadow read as a surface that returned nothing)."""
    rows = [r for r in run_real_benchmark(rgbd_real, methods=("pixel",)) if r["id"] in ("next_to_object-09", "container-02")]
    assert len(rows) == 2
    for r in rows:
        assert r["status"] == "ok" and r["pe_cm"] <= 5.0, r


def test_the_verdict_at_the_marker_from_the_footprints_cells_alone_is_the_whole_crops(rgbd_real):
    """refine.prepare(near_only=True) does the visibility work only under a footprint at P_init;
    on every real target (noisy real depth, shadows, occluded bands) the maps there, the verdict
    at the marker and its result are exactly those from the whole crop."""
    from pipeline.objects import object_geometry
    from pipeline.bench.real import _scene_config, object_observation, surface_point_cam
    from pipeline.refine import _candidates, fits_at_marker, footprint_kernel, prepare, result
    from pipeline.scene_model import build_scene_model
    doc = load_targets()
    frames, fits = {}, 0
    for t in doc["targets"]:
        if t["frame"] not in frames:
            rf = load_real_frame(rgbd_real, t["frame"], doc["frames"][t["frame"]])
            cfg = _scene_config(rf.sensor)
            frames[t["frame"]] = (rf, cfg, build_scene_model(rf.frame, cfg.scene))
        rf, cfg, hm = frames[t["frame"]]
        og = object_geometry(object_observation(tuple(t.get("object_size_m", (0.05, 0.08, 0.035)))), cfg.object)
        p_cam, _ = surface_point_cam(rf, t["pixel"], 0.04, t["gt"]["kind"] == "floor")
        p_init = rf.frame.T_world_cam[:3, :3] @ p_cam + rf.frame.T_world_cam[:3, 3]
        kernel, ax, ay = footprint_kernel(og, hm.cell_m, cfg.refine.footprint_margin_m)
        out = []
        for near in (True, False):
            pr = prepare(og, p_init, hm, cfg.refine, 0.0, kernel, near_only=near)
            cd = _candidates(pr.crop, pr.collision_top_m, pr.support_top_m, kernel, ax, ay, pr.n)
            ok, sup = fits_at_marker(cd, pr, cfg.refine)
            r = result(og, pr, cd, 0, sup, False, cfg.refine) if ok else None
            out.append((ok, sup, cd.rest_z_m[0], None if r is None else (tuple(r.p_star_world), r.message)))
        assert out[0] == out[1], t["id"]
        fits += out[0][0]
    assert 20 <= fits < len(doc["targets"])     # both verdicts are exercised
