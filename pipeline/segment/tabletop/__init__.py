"""`tabletop`: the geometric segmentation of an object standing on a support surface, from RGB-D.

1. Support plane by RANSAC (open3d `segment_plane`, repeated to get the few largest planes of a
   subsampled cloud). The support is the plane *under the prompt*: with a pose (T_world_cam not the
   identity) only near-horizontal planes count; of the planes the prompted point stands above by
   more than the noise, the nearest one (an object on a pedestal stands on the pedestal, not on the
   floor 30 cm below it; the object's own top face is above the click, so it never qualifies).
2. Points above it: per-pixel height over the plane (z * (n . ray) + d, no cloud needed), above
   `min_height` (adaptive: the plane's own residual noise) and below `max_height_m`.
3. Euclidean clusters on the organised cloud: neighbouring pixels belong together unless their
   depths jump by more than `edge_abs_m + edge_rel * z` (PCL's organised connected components).
   This splits an object from the one it touches wherever one occludes the other, and drops
   flying pixels (they jump to both sides). It is linear in the pixels, where DBSCAN on the same
   cloud was ~10x slower at 1280x720.
4. The cluster under the click (several clicks: their union; a box: the clusters mostly inside it).
5. Image-level refinement: GrabCut on a crop around the cluster, seeded by it: the eroded
   cluster is sure foreground, other clusters and pixels below the plane sure background, the rim
   (where depth has holes and the object's lowest millimetres read as plane) is decided by colour.

A name alone is refused (`bad_prompt`): geometry cannot read names; `sam`/`sam-http` (SAM 3) can.

Modules, in step order: grid (the working grid), plane + support (1), segmenter (2, and the steps
in order), clusters (3, 4), grabcut (5); config holds the options.
"""
from .config import TabletopConfig
from .segmenter import TabletopSegmenter, segment_tabletop

__all__ = ["TabletopConfig", "TabletopSegmenter", "segment_tabletop"]
