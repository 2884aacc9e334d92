"""The vehicle layer (/vehicle/...): the live vehicle (body box, arm, gripper point) and its flown
gripper path, and the click marker (/click: where the last 3D click hit the scene)."""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ..phases import COLOURS

if TYPE_CHECKING:
    import viser

PATH_CHUNK = 64          # flown-path segments per line node (only the last chunk is re-sent)
PATH_MIN_STEP_M = 0.005  # flown path: skip samples closer than this to the previous one


@dataclass
class VehicleLayer:
    root: "viser.FrameHandle"
    body: "viser.BoxHandle"
    gripper: "viser.IcosphereHandle"
    arm: "viser.LineSegmentsHandle"
    p_body_world: np.ndarray
    p_gripper_world: np.ndarray
    t: float = 0.0
    path_chunks: list["viser.LineSegmentsHandle"] = field(default_factory=list)
    path_points: list[np.ndarray] = field(default_factory=list)   # flown gripper path (world), decimated
    chunk_start: int = 0       # index in path_points where the last chunk begins

    @classmethod
    def draw(cls, scene: "viser.SceneApi", pb: np.ndarray, pg: np.ndarray) -> "VehicleLayer":
        root = scene.add_frame("/vehicle", show_axes=False)
        body = scene.add_box("/vehicle/body", color=COLOURS["vehicle"], dimensions=(0.30, 0.30, 0.08), position=pb)
        gripper = scene.add_icosphere("/vehicle/gripper", radius=0.015, color=COLOURS["gripper"], position=pg,
                                      subdivisions=2)
        arm = scene.add_line_segments("/vehicle/arm", np.stack([pb, pg])[None].astype(np.float32), COLOURS["vehicle"],
                                      thickness=3.0, thickness_units="screen")
        return cls(root=root, body=body, gripper=gripper, arm=arm, p_body_world=pb, p_gripper_world=pg)

    def nodes(self) -> dict[str, Any]:
        out = {"/vehicle": self.root, "/vehicle/body": self.body, "/vehicle/gripper": self.gripper,
               "/vehicle/arm": self.arm}
        out.update({f"/vehicle/path/{i:04d}": h for i, h in enumerate(self.path_chunks)})
        return out

    def move_to(self, pb: np.ndarray, pg: np.ndarray) -> None:
        self.body.position = pb
        self.gripper.position = pg
        self.arm.points = np.stack([pb, pg])[None].astype(np.float32)

    def record(self, scene: "viser.SceneApi", pb: np.ndarray, pg: np.ndarray) -> None:
        """Remember the pose and extend the flown path (only its last chunk is re-sent)."""
        self.p_body_world, self.p_gripper_world, self.t = pb, pg, time.time()
        if not self.path_points or np.linalg.norm(pg - self.path_points[-1]) >= PATH_MIN_STEP_M:
            self.path_points.append(pg)
            self._extend_path(scene)

    def _extend_path(self, scene: "viser.SceneApi") -> None:
        pts = self.path_points
        if len(pts) < 2:
            return
        new_chunk = not self.path_chunks
        if len(pts) - 1 - self.chunk_start > PATH_CHUNK:  # close the chunk; a new one starts at its last point
            self.chunk_start += PATH_CHUNK
            new_chunk = True
        p = np.asarray(pts[self.chunk_start:], np.float32)
        seg = np.stack([p[:-1], p[1:]], axis=1)
        if new_chunk:
            self.path_chunks.append(scene.add_line_segments(
                f"/vehicle/path/{len(self.path_chunks):04d}", seg, COLOURS["flown"], thickness=3.0,
                thickness_units="screen"))
        else:
            h = self.path_chunks[-1]
            h.points = seg
            h.colors = np.broadcast_to(np.asarray(COLOURS["flown"], np.uint8), seg.shape).copy()

    def remove(self) -> None:
        remove_nodes(self.nodes())


@dataclass
class ClickMarker:
    handle: "viser.IcosphereHandle | None" = None
    last_world: np.ndarray | None = None
    n_clicks: int = 0

    def mark(self, scene: "viser.SceneApi", hit: np.ndarray) -> None:
        self.last_world = hit
        self.n_clicks += 1
        self.handle = scene.add_icosphere("/click", radius=0.01, color=COLOURS["click"], position=hit, subdivisions=1)

    def nodes(self) -> dict[str, Any]:
        return {} if self.handle is None else {"/click": self.handle}

    def remove(self) -> None:
        remove_nodes(self.nodes())
        self.handle = None


def remove_nodes(nodes: dict[str, Any]) -> None:
    """Remove handles children first (a parent's removal may have taken a child already)."""
    for name in sorted(nodes, key=len, reverse=True):
        try:
            nodes[name].remove()
        except Exception:  # noqa: BLE001 - already gone with its parent
            pass
