"""The input's share of a registration, made before the edit arrives (`prepare_grey`)."""
from __future__ import annotations

from .config import RegistrationConfig
from .corners import input_corners
from .edges import input_gradmag
from .grey import Grey, coarse_size, scaled_size
from .keypoints import detect_keypoints


def prepare_grey(original, cfg: RegistrationConfig = RegistrationConfig()) -> Grey:
    """The input's grey copy with everything register_edit derives from the input alone made now:
    the smaller copies, its keypoints, its corners and its gradients (~8 ms at 1280x720). Made while
    the model call is in flight, these are off the time between the answer and the marker; the
    registration is the same whether they were made here or on demand."""
    go = original if isinstance(original, Grey) else Grey(original)
    h, w = go.shape
    go.at(coarse_size(w, h))                       # the coarse look and the ECCs' copies
    for px in (cfg.precheck_px, cfg.max_px):
        if px:
            go.at(scaled_size(w, h, px)[0])
    if cfg.ecc and cfg.features:                    # the re-framed path's (each makes its own copy)
        detect_keypoints(go, scaled_size(w, h, cfg.feature_px)[0], cfg.features, cfg)
        input_corners(go, scaled_size(w, h, cfg.flow_px)[0], cfg)
        input_gradmag(go, scaled_size(w, h, cfg.edge_px)[0])
    return go
