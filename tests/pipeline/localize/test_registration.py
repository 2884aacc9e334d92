"""The re-framed registration's refinement on its own: Lucas-Kanade on the input's corners (the
default), the dense-flow fit it replaced (still selectable), and the robust affine fit both use;
and which path register_edit takes (a zoom's ECC from the precheck, keypoints first on a changed
aspect, a squashed zoom still on the fast path)."""
import cv2
import numpy as np
import pytest

from pipeline.bench.editsim import reframe
from pipeline.bench.sample import make_sample_task
from pipeline.localize import registration as R
from pipeline.localize.registration.affine_fit import quantile, robust_affine

from .test_reframing import edit_like_a_provider


@pytest.fixture(scope="module")
def big():
    return make_sample_task(1280, 720).scene.color


def _worst_px(A, M_true, w, h, edit_shape):
    """Largest error (input px) over a grid of the input points the edit shows."""
    he, we = edit_shape[:2]
    g = np.stack(np.meshgrid(np.linspace(0.04, 0.96, 9) * w, np.linspace(0.04, 0.96, 9) * h), -1).reshape(-1, 2)
    P = np.hstack([g, np.ones((len(g), 1))])
    pt = P @ M_true.T
    shown = (pt[:, 0] >= 0) & (pt[:, 0] < we) & (pt[:, 1] >= 0) & (pt[:, 1] < he)
    return float((np.hypot(*(P @ A.T - pt).T) / np.sqrt(abs(np.linalg.det(M_true[:, :2]))))[shown].max())


@pytest.mark.parametrize("kind", ["crop_square", "pad_square", "reframe_3_2"])
def test_lk_refinement_brings_a_fit_several_px_off_within_half_a_pixel(big, kind):
    h, w = big.shape[:2]
    edited, info = edit_like_a_provider(big, kind, "jpeg", [(w / 2, h / 2)])
    M = np.array(info["M"])
    # a start 0.4 % off in scale and 2 px off in shift: 5-8 px at the far corners, worse than the
    # keypoint fits of the sample (1-1.7 px)
    start = M.copy()
    start[:, :2] *= 1.004
    start[:, 2] += (2.0, -1.5)
    assert _worst_px(start, M, w, h, edited.shape) > 3
    go, ge = R.Grey(big), R.Grey(edited)
    A = start
    for _ in range(3):                  # as many passes as register_edit allows
        (A,) = R.lk_refine(go, ge, A)
        assert A is not None
    assert _worst_px(A, M, w, h, edited.shape) < 0.5


def test_lk_refinement_gives_up_without_corners_on_the_edit(big):
    flat = np.full_like(big, 128)
    (A,) = R.lk_refine(R.Grey(flat), R.Grey(flat), np.eye(2, 3))
    assert A is None


@pytest.mark.parametrize("refine", ["lk", "dis"])
def test_register_edit_either_refinement_registers_a_square_crop(big, refine):
    h, w = big.shape[:2]
    edited, info = reframe(big, "crop_square", np.random.default_rng(0), [(w / 2, h / 2)])
    _, reg = R.register_edit(big, edited, R.RegistrationConfig(refine=refine, flow_passes=3 if refine == "dis" else 2))
    assert reg.kind == "orb+flow", reg.summary()
    A = np.diag([edited.shape[1] / w, edited.shape[0] / h]) @ reg.warp
    assert _worst_px(A, np.array(info["M"]), w, h, edited.shape) < 0.6


def _lstsq_reference(xs, ys, fx, fy, gx, gy, g2, along_gradient):
    """The fit as it was written before (numpy's lstsq in pixels, np.percentile)."""
    if along_gradient:
        gn = np.sqrt(g2)
        ux, uy = gx / gn, gy / gn
        X = np.stack([ux * xs, ux * ys, ux, uy * xs, uy * ys, uy], 1)
        T = ux * (xs + fx) + uy * (ys + fy)
    else:
        X = np.stack([xs, ys, np.ones_like(xs)], 1)
        T = np.stack([xs + fx, ys + fy], 1)
    m = np.ones(len(xs), bool)
    for _ in range(3):
        D, *_ = np.linalg.lstsq(X[m], T[m], rcond=None)
        r = np.abs(X @ D - T) if along_gradient else np.hypot(*(X @ D - T).T)
        m = r < max(0.5 if along_gradient else 1.0, float(np.percentile(r[m], 80)))
    return D.reshape(2, 3) if along_gradient else D.T


@pytest.mark.parametrize("along_gradient", [False, True])
def test_robust_affine_solves_what_lstsq_solved(along_gradient):
    """Normal equations in centred coordinates give the same trimmed least-squares affine."""
    rng = np.random.default_rng(1)
    n = 3000
    xs, ys = rng.integers(0, 640, n).astype(float), rng.integers(0, 360, n).astype(float)
    A_true = np.array([[1.003, 0.002, 1.4], [-0.001, 0.998, -0.7]])
    q = np.stack([xs, ys, np.ones(n)], 1) @ A_true.T
    fx, fy = q[:, 0] - xs + rng.normal(0, 0.3, n), q[:, 1] - ys + rng.normal(0, 0.3, n)
    fx[:200] += 15.0                     # a local edit: outliers of the global fit
    gx, gy = rng.normal(0, 30, n), rng.normal(0, 30, n)
    g2 = gx * gx + gy * gy
    D = robust_affine(xs, ys, fx, fy, gx, gy, g2, (640, 360), along_gradient=along_gradient)
    ref = _lstsq_reference(xs, ys, fx, fy, gx, gy, g2, along_gradient)
    assert D is not None and np.allclose(D[:2], ref, atol=1e-9)
    assert np.abs(D[:2] - A_true).max() < 0.05


def test_quantile_is_numpys_percentile():
    r = np.random.default_rng(2).exponential(size=1001)
    for q in (0.0, 0.5, 0.8, 1.0):
        assert quantile(r, q) == pytest.approx(float(np.percentile(r, 100 * q)))


def test_zoom_goes_on_from_the_precheck_and_lands_on_the_true_warp(big):
    h, w = big.shape[:2]
    edited, info = edit_like_a_provider(big, "zoom_in", "jpeg", [(w / 2, h / 2)])
    _, reg = R.register_edit(big, edited)
    assert reg.kind == "identity+ecc", reg.summary()
    assert _worst_px(reg.warp, np.array(info["M"]), w, h, edited.shape) < 1.0   # ECC at 320 px: ~0.25 px there
    # the full ECC started from the 160 px precheck's warp ends where it ends from identity
    warp0, _ = R.ecc_affine(big, edited, None, 320)
    assert np.abs(reg.warp - warp0).max() < 0.05


def test_keypoints_decide_a_changed_aspect_before_any_ecc(big):
    # the 3:2 re-framing of the 16:9 sample looks close enough at 64 px for the ECC precheck; the
    # keypoints, needed anyway, say it is re-framed (crop and pad read below 0.7 there: no ECC at all)
    h, w = big.shape[:2]
    edited, info = edit_like_a_provider(big, "reframe_3_2", "webp", [(w / 2, h / 2)])
    _, reg = R.register_edit(big, edited)
    assert reg.tried[0] == "resize(keypoints: re-framed)", reg.summary()
    assert reg.kind == "orb+flow"
    A = np.diag([edited.shape[1] / w, edited.shape[0] / h]) @ reg.warp
    assert _worst_px(A, np.array(info["M"]), w, h, edited.shape) < 0.6


def test_a_squashed_zoom_still_takes_the_fast_path(big):
    # an editor that answers 1024x1024 for a 16:9 input by resizing it (no crop), zoomed by 6-10 %:
    # the aspect changed, but the keypoints' similarity is a small warp of the resized grid
    h, w = big.shape[:2]
    zoomed, info = reframe(big, "zoom_in", np.random.default_rng(1), [(w / 2, h / 2)])
    squashed = cv2.resize(zoomed, (1024, 1024), interpolation=cv2.INTER_AREA)
    _, reg = R.register_edit(big, squashed)
    assert reg.kind == "resize+ecc", reg.summary()
    assert _worst_px(reg.warp, np.array(info["M"]), w, h, zoomed.shape) < 0.5
