"""Job artefacts as files: marker overlay PNG, clouds as PLY, trajectory CSV, the planned-vs-flown
height plot (SVG). Pure functions of arrays and the stored JSON; the engine decides where they go."""
from __future__ import annotations

import io
from html import escape
from pathlib import Path
from typing import Any

import cv2
import numpy as np

NEON = (57, 255, 20)


def write_png(path: Path, rgb: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp.png")
    if not cv2.imwrite(str(tmp), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)):
        raise OSError(f"could not write {path}")
    tmp.replace(path)


def write_bytes(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(data)
    tmp.replace(path)


def marker_overlay(image_rgb: np.ndarray, pixel, status: str, candidates: list | None = None) -> np.ndarray:
    """The image with the localized pixel circled (magenta ring, visible on green and on wood),
    candidate blobs of a failed detection in orange, and the status written in the corner."""
    img = image_rgb.copy()
    h, w = img.shape[:2]
    r = max(10, int(round(min(w, h) * 0.025)))
    th = max(2, r // 5)
    for c in candidates or []:
        try:
            u, v = (int(round(float(x))) for x in c[:2])
        except (TypeError, ValueError):
            continue
        cv2.circle(img, (u, v), r, (255, 140, 0), th, cv2.LINE_AA)
    if pixel is not None:
        u, v = (int(round(float(x))) for x in pixel)
        cv2.circle(img, (u, v), r + th, (0, 0, 0), th + 2, cv2.LINE_AA)
        cv2.circle(img, (u, v), r + th, (255, 0, 255), th, cv2.LINE_AA)
        cv2.line(img, (u - 2 * r, v), (u - r, v), (255, 0, 255), th, cv2.LINE_AA)
        cv2.line(img, (u + r, v), (u + 2 * r, v), (255, 0, 255), th, cv2.LINE_AA)
    label = f"{status}" + ("" if pixel is None else f"  ({pixel[0]:.0f}, {pixel[1]:.0f})")
    scale = max(0.5, min(w, h) / 900)
    (tw, tht), _ = cv2.getTextSize(label, cv2.FONT_HERSHEY_SIMPLEX, scale, 2)
    cv2.rectangle(img, (0, 0), (tw + 16, tht + 16), (0, 0, 0), -1)
    cv2.putText(img, label, (8, tht + 8), cv2.FONT_HERSHEY_SIMPLEX, scale,
                (120, 255, 120) if status == "ok" else (255, 150, 150), 2, cv2.LINE_AA)
    return img


def ply_bytes(p_world: np.ndarray, colors_rgb: np.ndarray | None = None) -> bytes:
    """ASCII PLY (x y z [r g b]) - small clouds, readable by open3d, MeshLab, CloudCompare."""
    p = np.asarray(p_world, np.float64).reshape(-1, 3)
    buf = io.StringIO()
    buf.write("ply\nformat ascii 1.0\ncomment frame: world (z up, metres)\n")
    buf.write(f"element vertex {len(p)}\nproperty float x\nproperty float y\nproperty float z\n")
    if colors_rgb is not None:
        buf.write("property uchar red\nproperty uchar green\nproperty uchar blue\n")
    buf.write("end_header\n")
    if colors_rgb is None:
        np.savetxt(buf, p, fmt="%.5f")
    else:
        c = np.asarray(colors_rgb).reshape(-1, 3).astype(int)
        np.savetxt(buf, np.hstack([p, c]), fmt="%.5f %.5f %.5f %d %d %d")
    return buf.getvalue().encode()


def scene_cloud(frame, max_points: int = 120_000) -> tuple[np.ndarray, np.ndarray]:
    """The scene's coloured cloud in world, subsampled to max_points."""
    from pipeline.geometry import depth_to_points_cam, transform_points
    h, w = frame.depth_m.shape
    stride = max(1, int(np.ceil(np.sqrt(h * w / max_points))))
    p_cam, idx = depth_to_points_cam(frame.depth_m, frame.intrinsics, stride=stride)
    p_world = transform_points(frame.T_world_cam, p_cam)
    return p_world, frame.color[idx[:, 0], idx[:, 1]]


def trajectory_csv(traj: list[dict[str, Any]]) -> str:
    lines = ["t_s,x_m,y_m,z_m,vx_m_s,vy_m_s,vz_m_s,phase"]
    for s in traj:
        p, v = s["p_world"], s.get("v_world") or [0.0, 0.0, 0.0]
        lines.append(f"{s['t_s']:.3f},{p[0]:.5f},{p[1]:.5f},{p[2]:.5f},{v[0]:.4f},{v[1]:.4f},{v[2]:.4f},{s['phase']}")
    return "\n".join(lines) + "\n"


def height_plot_svg(planned: list[dict[str, Any]], flown: list[list[float]], t_release_s: float | None,
                    t_release_flown_s: float | None = None, width: int = 560, height: int = 240) -> str:
    """Planned vs flown gripper height over time, the release instant marked. `flown` holds
    [t_s (since the plan's start), z_m] pairs."""
    ml, mr, mt, mb = 48, 12, 26, 34
    pw, ph = width - ml - mr, height - mt - mb
    tp = [s["t_s"] for s in planned]
    zp = [s["p_world"][2] for s in planned]
    tf = [x[0] for x in flown]
    zf = [x[1] for x in flown]
    t_max = max([*tp, *tf, 1.0])
    z_all = [*zp, *zf] or [0.0, 1.0]
    z_lo, z_hi = min(z_all), max(z_all)
    pad = max(0.05, 0.1 * (z_hi - z_lo))
    z_lo, z_hi = z_lo - pad, z_hi + pad
    X = lambda t: ml + pw * t / t_max  # noqa: E731
    Y = lambda z: mt + ph * (1 - (z - z_lo) / (z_hi - z_lo))  # noqa: E731
    out = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" viewBox="0 0 {width} {height}" '
           f'font-family="sans-serif" font-size="11" role="img" aria-label="Planned and flown gripper height over time">',
           f'<rect width="{width}" height="{height}" fill="#11161c"/>',
           f'<text x="{ml}" y="16" fill="#e6edf3" font-size="12">Gripper height: planned vs flown</text>']
    for k in range(5):
        z = z_lo + (z_hi - z_lo) * k / 4
        out.append(f'<line x1="{ml}" x2="{ml + pw}" y1="{Y(z):.1f}" y2="{Y(z):.1f}" stroke="#2d333b"/>')
        out.append(f'<text x="{ml - 4}" y="{Y(z) + 4:.1f}" fill="#8b949e" text-anchor="end">{z:.2f}</text>')
    for k in range(6):
        t = t_max * k / 5
        out.append(f'<text x="{X(t):.1f}" y="{mt + ph + 14}" fill="#8b949e" text-anchor="middle">{t:.0f}</text>')
    out.append(f'<text x="{ml + pw / 2}" y="{height - 4}" fill="#8b949e" text-anchor="middle">time (s)</text>')
    out.append(f'<text x="12" y="{mt + ph / 2}" fill="#8b949e" text-anchor="middle" transform="rotate(-90 12 {mt + ph / 2})">z (m)</text>')
    if tp:
        pts = " ".join(f"{X(t):.1f},{Y(z):.1f}" for t, z in zip(tp, zp))
        out.append(f'<polyline points="{pts}" fill="none" stroke="#58a6ff" stroke-width="2" stroke-dasharray="6 3"/>')
    if tf:
        pts = " ".join(f"{X(t):.1f},{Y(z):.1f}" for t, z in zip(tf, zf))
        out.append(f'<polyline points="{pts}" fill="none" stroke="#f0883e" stroke-width="2"/>')
    for t_rel, lab, col in ((t_release_s, "planned release", "#58a6ff"), (t_release_flown_s, "released", "#3fb950")):
        if t_rel is not None:
            out.append(f'<line x1="{X(t_rel):.1f}" x2="{X(t_rel):.1f}" y1="{mt}" y2="{mt + ph}" stroke="{col}" stroke-width="1.5"/>')
            out.append(f'<text x="{X(t_rel) + 3:.1f}" y="{mt + 10 + (12 if col == "#3fb950" else 0)}" fill="{col}">{escape(lab)}</text>')
    out.append(f'<g transform="translate({ml + pw - 150},{mt + ph - 30})">'
               '<line x1="0" x2="18" y1="0" y2="0" stroke="#58a6ff" stroke-width="2" stroke-dasharray="6 3"/>'
               '<text x="22" y="4" fill="#e6edf3">planned</text>'
               '<line x1="80" x2="98" y1="0" y2="0" stroke="#f0883e" stroke-width="2"/>'
               '<text x="102" y="4" fill="#e6edf3">flown</text></g>')
    out.append("</svg>")
    return "\n".join(out)


def overlay_png(job_id: str, edited_path: Path, scene_color: np.ndarray, rev: dict[str, Any] | None) -> bytes:
    """The marker overlay of a revision as PNG: on the stored edit when there is one (resized to the
    scene image), else on the scene image. `rev`: the stored revision, None when there is none."""
    from .domain_errors import NotFound
    if edited_path.is_file():
        from pipeline.task import read_color
        img = read_color(edited_path, "edited")
    elif rev is None:
        raise NotFound(f"job {job_id} has no localization yet")
    else:
        img = scene_color
    pixel = (rev or {}).get("pixel")
    det = (rev or {}).get("detection") or {}
    cands = [b.get("pixel") for b in det.get("blobs") or [] if isinstance(b, dict) and b.get("pixel")]
    h, w = scene_color.shape[:2]
    if img.shape[:2] != (h, w):
        img = cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA)
    out = marker_overlay(img, pixel, (rev or {}).get("status") or "no plan", cands)
    ok, buf = cv2.imencode(".png", cv2.cvtColor(out, cv2.COLOR_RGB2BGR))
    return buf.tobytes()
