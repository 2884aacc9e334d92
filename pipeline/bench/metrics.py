"""Benchmark metrics: Marker Prediction Success (MPS), Placement Error (PE), Placement Success
(PS@5 cm), per-stage latency and the stage-wise failure breakdown.

Definitions (per method, over its N tasks):
* MPS  = % of tasks whose localization returned status `ok` (for edit models: a detectable marker
         and an unaltered scene; for gt/click it is trivially 100).
* PE   = |P* - P_GT| in cm, over the tasks that produced a P* (n_placed); mean, median, p90.
* PS   = % of *all* N tasks with a P* and PE <= 5 cm (a failed task is a failed placement); for a
         task whose region names allowed yaws (orientation) the object's long axis must be one of them too.
* yaw error = how far (deg) the placed object's long axis is from the allowed ones (0 inside), over
         the tasks with allowed yaws that produced a P*.
* latency = per-task wall time of localization + the pipeline stages (ms), p50/p90/mean.
* failures by stage from pipeline.errors.STAGE_OF_STATUS (localization/grounding/refinement/planning).
"""
from __future__ import annotations

from collections import Counter
from typing import Any, Iterable

import numpy as np

from ..errors import STAGE_OF_STATUS, Status

PS_THRESHOLD_CM = 5.0
FAILURE_STAGES = ("localization", "grounding", "refinement", "planning", "input")
LATENCY_STAGES = ("localize", "ground", "object", "scene", "refine", "plan", "total")


def pe_cm(p_star, p_gt) -> float | None:
    if p_star is None or p_gt is None:
        return None
    return float(np.linalg.norm(np.asarray(p_star, float) - np.asarray(p_gt, float)) * 100.0)


def in_region(p, region: dict | None) -> bool | None:
    """Whether the object's base point p lies in the task's acceptable region (None if unknown)."""
    if p is None or not region:
        return None if not region else False
    x, y = float(p[0]), float(p[1])
    t = region.get("type")
    if t == "box_xy":
        inside = region["xmin"] <= x <= region["xmax"] and region["ymin"] <= y <= region["ymax"]
        for (a0, b0, a1, b1) in region.get("exclude", []):
            if a0 <= x <= a1 and b0 <= y <= b1:
                inside = False
        return bool(inside)
    if t == "disk_xy":
        return bool(np.hypot(x - region["cx"], y - region["cy"]) <= region["r"])
    return None


def _pct(k: int, n: int) -> float:
    return round(100.0 * k / n, 2) if n else 0.0


def _stats(xs: list[float]) -> dict[str, float | None]:
    if not xs:
        return {"mean": None, "median": None, "p90": None, "max": None}
    a = np.asarray(xs, float)
    return {"mean": round(float(a.mean()), 4), "median": round(float(np.median(a)), 4),
            "p90": round(float(np.percentile(a, 90)), 4), "max": round(float(a.max()), 4)}


def stage_of(status: str) -> str | None:
    if status == Status.OK.value:
        return None
    try:
        return STAGE_OF_STATUS.get(Status(status), "unknown")
    except ValueError:
        return "unknown"


def summarize(rows: Iterable[dict[str, Any]], ps_threshold_cm: float = PS_THRESHOLD_CM) -> dict[str, Any]:
    rows = list(rows)
    n = len(rows)
    loc_ok = sum(1 for r in rows if r.get("loc_status") == "ok")
    pes = [r["pe_cm"] for r in rows if r.get("pe_cm") is not None]
    ps = sum(1 for r in rows if r.get("pe_cm") is not None and r["pe_cm"] <= ps_threshold_cm and r.get("yaw_ok", True))
    yaw_errs = [r["yaw_err_deg"] for r in rows if r.get("yaw_err_deg") is not None]
    regs = [r.get("in_region") for r in rows if r.get("in_region") is not None]
    status_counts = Counter(r["status"] for r in rows)
    failures = Counter(stage_of(r["status"]) for r in rows if r["status"] != "ok")
    lat: dict[str, dict] = {}
    for st in LATENCY_STAGES:
        xs = [float(r["timings_ms"][st]) for r in rows if st in (r.get("timings_ms") or {})]
        if xs:
            a = np.asarray(xs)
            lat[st] = {"p50": round(float(np.median(a)), 3), "p90": round(float(np.percentile(a, 90)), 3),
                       "mean": round(float(a.mean()), 3)}
    pe = _stats(pes)
    return {
        "n": n, "n_placed": len(pes), "mps": _pct(loc_ok, n),
        "pe_mean_cm": pe["mean"], "pe_median_cm": pe["median"], "pe_p90_cm": pe["p90"], "pe_max_cm": pe["max"],
        "ps": _pct(ps, n), "ps_threshold_cm": ps_threshold_cm,
        "in_region_pct": _pct(sum(bool(x) for x in regs), len(regs)) if regs else None,
        "latency_ms": lat, "latency_ms_p50": lat.get("total", {}).get("p50"),
        **({"yaw_err_mean_deg": round(float(np.mean(yaw_errs)), 3), "yaw_err_max_deg": round(float(np.max(yaw_errs)), 3),
            "yaw_ok_pct": _pct(sum(bool(r.get("yaw_ok")) for r in rows if "yaw_ok" in r), sum("yaw_ok" in r for r in rows))}
           if yaw_errs else {}),
        "status_counts": dict(sorted(status_counts.items())),
        "failures_by_stage": {s: failures.get(s, 0) for s in FAILURE_STAGES if failures.get(s, 0)} | (
            {"unknown": failures["unknown"]} if failures.get("unknown") else {}),
    }


def by_category(rows: Iterable[dict[str, Any]], ps_threshold_cm: float = PS_THRESHOLD_CM) -> dict[str, dict]:
    groups: dict[str, list] = {}
    for r in rows:
        groups.setdefault(r.get("category") or "uncategorised", []).append(r)
    return {c: summarize(g, ps_threshold_cm) for c, g in sorted(groups.items())}
