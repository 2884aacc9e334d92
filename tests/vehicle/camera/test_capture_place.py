"""`place` on a task directory written by `capture` (from a TUM folder of a real desk frame) gives the
same plan as on the hand-built task directory of the same frame and pose."""
import contextlib
import io
import json
import shutil

import numpy as np

from cli import main
from pipeline.geometry import CameraIntrinsics, RGBDFrame
from pipeline.pose_stream import matrix_to_quat
from pipeline.task import read_color, read_depth

from ...pipeline.test_real_frames import _table_pose


def run(*argv) -> tuple[int, dict]:
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main([*map(str, argv)])
    return rc, json.loads(buf.getvalue().strip().splitlines()[-1])


def rounded(x, nd=6):
    if isinstance(x, dict):
        return {k: rounded(v, nd) for k, v in x.items() if k != "timings_ms"}
    if isinstance(x, list):
        return [rounded(v, nd) for v in x]
    return round(x, nd) if isinstance(x, float) else x


def test_place_on_a_captured_task_matches_the_hand_built_one(rgbd_real, tmp_path):
    src = rgbd_real / "tum-fr2-desk-slambook"
    meta = json.loads((src / "intrinsics.json").read_text())
    intr = CameraIntrinsics(meta["fx"], meta["fy"], meta["cx"], meta["cy"], meta["width"], meta["height"])
    frame = RGBDFrame(read_color(src / "color" / "1.png", "c"), read_depth(src / "depth" / "1.png", 5000.0, "d"), intr)
    T = _table_pose(frame)
    instruction = "put the mug on the desk in front of the keyboard"
    # hand-built: the PNGs as they are, the pose worked out by hand
    hand = tmp_path / "hand"
    hand.mkdir()
    shutil.copy(src / "color" / "1.png", hand / "scene_color.png")
    shutil.copy(src / "depth" / "1.png", hand / "scene_depth.png")
    (hand / "task.json").write_text(json.dumps({"instruction": instruction, "scene": {
        "color": "scene_color.png", "depth": "scene_depth.png", "depth_scale": 5000.0,
        "intrinsics": intr.to_dict(), "T_world_cam": T.tolist()}}))
    # the same frame as a TUM sequence: the camera held still over the frame's time
    tum = tmp_path / "tum"
    (tum / "rgb").mkdir(parents=True)
    (tum / "depth").mkdir()
    shutil.copy(src / "color" / "1.png", tum / "rgb" / "100.000000.png")
    shutil.copy(src / "depth" / "1.png", tum / "depth" / "100.004000.png")
    (tum / "rgb.txt").write_text("# color images\n100.000000 rgb/100.000000.png\n")
    (tum / "depth.txt").write_text("# depth maps\n100.004000 depth/100.004000.png\n")
    w, x, y, z = matrix_to_quat(T[:3, :3])
    gt = " ".join(f"{v:.12f}" for v in (*T[:3, 3], x, y, z, w))
    (tum / "groundtruth.txt").write_text(f"# timestamp tx ty tz qx qy qz qw\n99.9 {gt}\n100.1 {gt}\n")
    (tmp_path / "intr.json").write_text(json.dumps(meta))
    rc, rep = run("capture", tum, "--intrinsics", tmp_path / "intr.json", "--instruction", instruction,
                  "--out", tmp_path / "captured", "--json")
    assert rc == 0, rep
    assert rep["skew_ms"] == 4.0
    plans = [run("place", d, "--pixel", "330,400", "--json") for d in (hand, tmp_path / "captured")]
    (rc_h, p_h), (rc_c, p_c) = plans
    assert rc_h == 0 and p_h["status"] == "ok", p_h["message"]
    assert rc_c == 0
    p_h.pop("task_id"), p_c.pop("task_id")
    assert rounded(p_c) == rounded(p_h)
    assert len(p_c["trajectory"]) == len(p_h["trajectory"]) > 10
    assert np.allclose(p_c["p_star_world"], p_h["p_star_world"], atol=1e-6)
