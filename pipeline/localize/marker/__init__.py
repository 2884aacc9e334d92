"""Find the neon-green placement dot that an image-editing model added, and judge the edit.

Steps: (1) map the edited image onto the input pixel grid (../registration: per-axis resize + an
affine ECC for the few-pixel shift/zoom editors introduce; keypoints + RANSAC similarity refined
by Lucas-Kanade when the edit was re-framed - cropped, padded, zoomed, rotated); input pixels the
edit does not show are masked out of every later test, and a dot the model drew where the edit
shows no input (padding, an out-painted margin) is `marker_out_of_view`; (2) normalise global
colour/lighting with a per-channel gain/offset fit; (3) a pixel is a marker candidate when it is
neon green *and* became greener than the original there (so green things already in the scene are
never taken for the marker); (4) connected components -> plausible dots, minus green objects of
the original that the edit merely moved; (5) what changed outside the dots - pixels beyond the
original's local range, and local warps seen as residual optical flow - decides scene_distorted /
object_hallucinated (a dominant region of colours the scene does not have nearby).

The outcome uses the shared status vocabulary; the evidence (masks, blobs, change map, warp) is
returned so the console can show why.

One module per concept:
  detect.py      detect_marker: the stages in order, the side thread
  prepared.py    PreparedInput / prepare_input: the input's share, made before the edit arrives
  colour.py      the global colour fit
  masks.py       the marker masks: neon and greener than the original (strong, faint)
  candidates.py  dot candidates: components, moved green objects dropped, close ones merged
  change.py      the intensity change test and the changed regions (new object or altered)
  local_warp.py  the local-warp test: residual optical flow
  margin.py      the marker out of view: dots in the margin, dots cut by the edit's edge
  verdict.py     evidence -> status, pixel, message: an ordered rule list
  config.py, result.py  MarkerConfig, MarkerDetection
"""
# the registration names this module re-exported before it became a package (callers import them from here)
from ..registration import (Grey, Registration, RegistrationConfig, apply_warp, coverage_mask,  # noqa: F401
                            map_to_input_grid, prepare_grey, register_affine, register_edit, shrink)
from .config import MarkerConfig
from .detect import detect_marker
from .prepared import PreparedInput, prepare_input
from .result import MarkerDetection

__all__ = ["MarkerConfig", "MarkerDetection", "PreparedInput", "detect_marker", "prepare_input"]
