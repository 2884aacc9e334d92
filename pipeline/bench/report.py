"""Benchmark report: summary.json, results.jsonl, results.json, report.md and SVG plots.

A report directory keeps every run it has seen under `runs/<method>.json` (rows + metadata), so
running several localizers into the same --out, or `bench report A B --out C`, combines them into
one table (a later run of the same method replaces the earlier one).
"""
from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import numpy as np

from .localizers import BENCH_LOCALIZERS
from .metrics import FAILURE_STAGES, LATENCY_STAGES, PS_THRESHOLD_CM, by_category, summarize
from .svg import cdf_chart, grouped_bars

CATEGORY_SHORT = {"direct_surface": "Direct Surface", "relative_positioning": "Relative Positioning",
                  "semantic_disambiguation": "Semantic Disambiguation", "variable_texture": "Variable Texture",
                  "orientation": "Orientation"}

# The paper's table, for reference only (not measured here).
PAPER_TABLE = [
    ("GT", "0.0", "100", "-", "-"), ("User-Click", "1.2", "96", "-", "-"), ("RoboPoint", "2.6", "82", "-", "-"),
    ("AnyPlace", "3.1", "78", "-", "-"), ("MOKA", "2.8", "80", "-", "-"),
    ("Nano Banana Pro", "1.8", "87", "94", "~12 s"), ("Qwen-Image-Edit", "2.2", "84", "-", "-"),
    ("Kling", "2.4", "82", "-", "-"),
]


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name)


def save_run(report_dir: str | Path, rows: list[dict], meta: dict) -> Path:
    d = Path(report_dir) / "runs"
    d.mkdir(parents=True, exist_ok=True)
    p = d / f"{_safe(meta['name'])}.json"
    p.write_text(json.dumps({"meta": meta, "rows": rows}))
    return p


def load_runs(*report_dirs: str | Path) -> dict[str, dict]:
    runs: dict[str, dict] = {}
    for rd in report_dirs:
        for p in sorted((Path(rd) / "runs").glob("*.json")):
            doc = json.loads(p.read_text())
            runs[doc["meta"]["name"]] = doc
    return runs


def _f(x, nd=2, dash="-") -> str:
    return dash if x is None else f"{x:.{nd}f}"


def build_summary(runs: dict[str, dict]) -> dict[str, dict]:
    out = {}
    for name, doc in runs.items():
        s = summarize(doc["rows"])
        out[name] = {"n": s["n"], "mps": s["mps"], "pe_mean_cm": s["pe_mean_cm"], "pe_median_cm": s["pe_median_cm"],
                     "pe_p90_cm": s["pe_p90_cm"], "ps": s["ps"], "n_placed": s["n_placed"],
                     "latency_ms_p50": s["latency_ms_p50"], "wall_s": doc["meta"].get("wall_s")}
    return out


def write_report(report_dir: str | Path, runs: dict[str, dict] | None = None, title: str = "AERMANI-PLACE benchmark",
                 extra_md: str = "") -> dict[str, Any]:
    """(Re)write every report file in report_dir from `runs` (default: the runs stored there)."""
    out = Path(report_dir)
    out.mkdir(parents=True, exist_ok=True)
    runs = runs if runs is not None else load_runs(out)
    summary = build_summary(runs)
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    with open(out / "results.jsonl", "w") as fh:
        for name, doc in runs.items():
            for r in doc["rows"]:
                fh.write(json.dumps(r) + "\n")
    full = {name: {"meta": doc["meta"], "summary": summarize(doc["rows"]), "by_category": by_category(doc["rows"]),
                   "rows": doc["rows"]} for name, doc in runs.items()}
    (out / "results.json").write_text(json.dumps(full, indent=1))
    _plots(out, runs, full)
    md = render_markdown(runs, full, title) + extra_md
    (out / "report.md").write_text(md)
    return summary


def _cats(full: dict) -> list[str]:
    cats = []
    for v in full.values():
        for c in v["by_category"]:
            if c not in cats:
                cats.append(c)
    order = list(CATEGORY_SHORT)
    return sorted(cats, key=lambda c: order.index(c) if c in order else 99)


def render_markdown(runs: dict[str, dict], full: dict, title: str) -> str:
    L = [f"# {title}", ""]
    metas = [d["meta"] for d in runs.values()]
    if metas:
        tdirs = sorted({m.get("tasks_dir", "?") for m in metas})
        L.append(f"Task set: {', '.join(f'`{t}`' for t in tdirs)}; {max(m.get('n', 0) for m in metas)} tasks. "
                 f"PS threshold {PS_THRESHOLD_CM:g} cm. Machine: {metas[0].get('cpu_count')} CPU cores.")
        L.append("")
    L += ["## Results", "",
          "| Method | N | MPS (%) | PE mean (cm) | PE median (cm) | PE p90 (cm) | PS@5cm (%) | Latency p50 (ms) | Run wall time (s) |",
          "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for name, v in full.items():
        s, m = v["summary"], v["meta"]
        mps = "n/a" if m.get("localizer") in BENCH_LOCALIZERS else _f(s["mps"], 1)
        L.append(f"| {name} | {s['n']} | {mps} | {_f(s['pe_mean_cm'])} | {_f(s['pe_median_cm'])} | {_f(s['pe_p90_cm'])} | "
                 f"{_f(s['ps'], 1)} | {_f(s['latency_ms_p50'], 1)} | {_f(m.get('wall_s'), 1)} |")
    L += ["", "PE is over the tasks that produced a P* (see N placed below); PS counts every other task as a failure. "
          "MPS is n/a for gt/click, which place no marker.", ""]
    cats = _cats(full)
    L += ["## By category (PE mean cm / PS %)", "",
          "| Method | " + " | ".join(CATEGORY_SHORT.get(c, c) for c in cats) + " |", "|---|" + "---:|" * len(cats)]
    for name, v in full.items():
        cells = []
        for c in cats:
            s = v["by_category"].get(c)
            cells.append("-" if s is None else f"{_f(s['pe_mean_cm'])} / {_f(s['ps'], 0)}" + (
                "" if s.get("yaw_err_mean_deg") is None else f" (yaw err {_f(s['yaw_err_mean_deg'], 1)} deg)") + (
                "" if v["meta"].get("localizer") in BENCH_LOCALIZERS else f" (MPS {_f(s['mps'], 0)})"))
        L.append(f"| {name} | " + " | ".join(cells) + " |")
    L += ["", "## Stage-wise failure breakdown", "",
          "| Method | N placed | " + " | ".join(FAILURE_STAGES) + " | statuses |", "|---|---:|" + "---:|" * len(FAILURE_STAGES) + "---|"]
    for name, v in full.items():
        s = v["summary"]
        fb = s["failures_by_stage"]
        st = ", ".join(f"{k}: {n}" for k, n in s["status_counts"].items())
        L.append(f"| {name} | {s['n_placed']} | " + " | ".join(str(fb.get(k, 0)) for k in FAILURE_STAGES) + f" | {st} |")
    L += ["", "## Per-stage latency (p50 / p90 ms per task)", "",
          "| Method | " + " | ".join(LATENCY_STAGES) + " |", "|---|" + "---:|" * len(LATENCY_STAGES)]
    for name, v in full.items():
        lat = v["summary"]["latency_ms"]
        L.append(f"| {name} | " + " | ".join(
            (f"{lat[k]['p50']:.1f} / {lat[k]['p90']:.1f}" if k in lat else "-") for k in LATENCY_STAGES) + " |")
    L += ["", "Run wall time is the whole `bench run` for the method (loading, localization, placement, scoring; "
          "workers as in results.json meta).", "",
          "## Plots", "", "![PE CDF](pe_cdf.svg)", "", "![PE by category](pe_by_category.svg)", "",
          "![Per-stage latency](latency_stages.svg)", "",
          "## The paper's table (reference, not measured here)", "",
          "| Method | PE (cm) | PS (%) | MPS (%) | Latency |", "|---|---:|---:|---:|---:|"]
    L += [f"| {a} | {b} | {c} | {d} | {e} |" for a, b, c, d, e in PAPER_TABLE]
    L += ["", "Definitions: MPS = % of tasks whose localization returned `ok` (a detectable marker and an "
          "unaltered scene); PE = |P* - P_GT| (cm), P* the refined object base point, P_GT where its base should "
          f"rest; PS = % of all tasks with PE <= {PS_THRESHOLD_CM:g} cm (orientation tasks: and the object's long axis "
          "in the allowed directions; yaw err = degrees from them, mean over placed tasks). Failures are attributed to a stage with "
          "pipeline.errors.STAGE_OF_STATUS.", ""]
    return "\n".join(L)


def _plots(out: Path, runs: dict, full: dict) -> None:
    series = {n: [r["pe_cm"] for r in d["rows"] if r.get("pe_cm") is not None] for n, d in runs.items()}
    allv = [v for vs in series.values() for v in vs]
    xmax = min(10.0, max(allv)) if allv else 5.0
    (out / "pe_cdf.svg").write_text(cdf_chart(series, "Placement error CDF", "PE (cm)", xmax=max(1.0, xmax),
                                              vline=PS_THRESHOLD_CM))
    cats = _cats(full)
    s2 = {n: [(v["by_category"].get(c) or {}).get("pe_mean_cm") for c in cats] for n, v in full.items()}
    (out / "pe_by_category.svg").write_text(grouped_bars([CATEGORY_SHORT.get(c, c).split()[0] for c in cats], s2,
                                                         "Mean PE by category", "PE (cm)"))
    stages = [s for s in LATENCY_STAGES if s != "total"]
    names = list(full)
    s3 = {st: [(full[n]["summary"]["latency_ms"].get(st) or {}).get("p50") for n in names] for st in stages}
    (out / "latency_stages.svg").write_text(grouped_bars(names, s3, "Per-stage latency (p50)", "ms", stacked=True))
