"""The console's 3D view: a viser server (its own port, same process) showing the scene, the plan
and the live vehicle, embedded in the operator page through the console's door.

What is drawn (node names, see `View3D.state()`), one layer each:
  /scene/cloud        the scene depth as a coloured point cloud (<= ~150k points, float32)   scene_layer.py
  /scene/camera       the scene camera's frustum with its image, at T_world_cam
  /scene/collision    the planner's height map as columns (hidden; GUI checkbox "Collision geometry")
  /plan/...           P_init and P* (distinct colours + labels), the object cloud at X_init and at  plan_layer.py
                      P*, the trajectory coloured by phase, the release point
  /vehicle/...        the live vehicle (body box, arm, gripper point) and its flown path        vehicle_layer.py
  /click              where the last 3D click hit the scene                                    vehicle_layer.py

Colours and phases: server/phases.py (the page reads the same table from GET /api/v1/info).

Clicks: viser sends a ray; the hit is cast here, on the server, against the triangulated scene
depth (open3d RaycastingScene), i.e. the surface the operator sees. The callback gets the hit
point in world and runs ON A VISER THREAD (a ThreadPoolExecutor worker), never on the caller's
asyncio loop: hand it over with `loop.call_soon_threadsafe`. `scene_pixel_of()` turns the hit
into the scene-image pixel that the override API takes.

Thread-safety: every public method may be called from any thread (one lock); viser's handle
updates are queued to its own loop. viser is imported lazily, so importing this package is cheap.
"""
from ..phases import COLOURS, PHASES
from .camera import frame_camera
from .guard import UPSTREAM_SECRET_HEADER, only_with_secret
from .plan_layer import RETRACT_BESIDE_M
from .plan_view import PlanView, phase_segments, plan_focus_points
from .view import View3D

__all__ = ["COLOURS", "PHASES", "RETRACT_BESIDE_M", "UPSTREAM_SECRET_HEADER", "PlanView", "View3D", "frame_camera",
           "only_with_secret", "phase_segments", "plan_focus_points"]
