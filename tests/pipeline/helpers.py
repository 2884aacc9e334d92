"""Small builders for pipeline tests."""
import cv2
import numpy as np

from pipeline.geometry import project_world

NEON = (57, 255, 20)


def gt_pixel(task, p_world=None):
    p = task.p_gt_world if p_world is None else np.asarray(p_world, float)
    uv, _ = project_world(p, task.scene.intrinsics, task.scene.T_world_cam)
    return float(uv[0, 0]), float(uv[0, 1])


def draw_dot(img, u, v, r=6, color=NEON):
    out = img.copy()
    cv2.circle(out, (int(round(u)), int(round(v))), r, color, -1, cv2.LINE_AA)
    return out


def jpeg(img, quality=75):
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(img, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, quality])
    return cv2.cvtColor(cv2.imdecode(buf, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)


def shift_zoom(img, dx, dy, zoom=1.0):
    h, w = img.shape[:2]
    M = cv2.getRotationMatrix2D((w / 2, h / 2), 0, zoom)
    M[:, 2] += (dx, dy)
    return cv2.warpAffine(img, M, (w, h), borderMode=cv2.BORDER_REFLECT)


def map_point_forward(u, v, dx, dy, zoom, w, h):
    """Where input pixel (u, v) lands after shift_zoom."""
    M = cv2.getRotationMatrix2D((w / 2, h / 2), 0, zoom)
    M[:, 2] += (dx, dy)
    return M @ np.array([u, v, 1.0])


def fcl_objects(parts):
    """python-fcl collision objects of the parts' true meshes (the judge of every accepted pose)."""
    from pipeline.bench.fcl_judge import scene_objects
    return scene_objects(parts)
