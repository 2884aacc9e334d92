"""python-fcl on a generated scene's true meshes: the independent judge of refined poses (the
height map and the refinement never see these meshes)."""
from __future__ import annotations

import numpy as np


def scene_objects(parts) -> list:
    import fcl
    objs = []
    for p in parts:
        v, f = np.asarray(p.mesh.vertices, float), np.asarray(p.mesh.triangles, np.int32)
        m = fcl.BVHModel()
        m.beginModel(len(v), len(f))
        m.addSubModel(v, f)
        m.endModel()
        objs.append(fcl.CollisionObject(m, fcl.Transform()))
    return objs


def object_collides(objs, shape: str, size, p_base, yaw_deg: float = 0.0, shrink_m: float = 0.002) -> bool:
    """Does the held object (box sx, sy, sz | cyl r, h) resting at p_base, turned yaw_deg about +z
    from how it is held, shrunk by shrink_m on every side, touch any scene mesh?"""
    import fcl
    if shape == "cyl":
        r, h = size
        geom, h_m = fcl.Cylinder(float(r) - shrink_m, float(h) - 2 * shrink_m), float(h)
    else:
        geom, h_m = fcl.Box(*(float(s) - 2 * shrink_m for s in size)), float(size[2])
    c, s = np.cos(np.radians(yaw_deg)), np.sin(np.radians(yaw_deg))
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    o = fcl.CollisionObject(geom, fcl.Transform(R, np.asarray(p_base, float) + [0.0, 0.0, h_m / 2 + shrink_m]))
    return any(fcl.collide(o, x, fcl.CollisionRequest(), fcl.CollisionResult()) for x in objs)
