"""`aermani-place bench generate|run|report|editsim|segment`: the placement benchmark."""
from __future__ import annotations

import argparse
import sys

from .args import key_values


def register(sub) -> None:
    p = sub.add_parser("bench", help="benchmark: generate tasks, run localizers, report")
    bs = p.add_subparsers(dest="bench_command", metavar="SUBCOMMAND")
    bs.required = True

    g = bs.add_parser("generate", help="write a procedural task set (4 categories) to OUT_DIR")
    g.add_argument("out_dir")
    g.add_argument("--n", type=int, default=100)
    g.add_argument("--seed", type=int, default=0)
    g.add_argument("--width", type=int, default=1280)
    g.add_argument("--height", type=int, default=720)
    g.add_argument("--workers", type=int, default=2)
    g.add_argument("--no-noise", action="store_true", help="clean depth (no stereo noise model)")
    g.add_argument("--sensor", choices=("zed", "kinect", "mixed"), default=None,
                   help="the scene camera's depth model, named in task.json scene.sensor: zed (stereo), kinect "
                        "(structured light: projector shadows, 1/8-px disparity steps), mixed (even tasks zed, odd "
                        "kinect); default: the stereo model and no sensor named (today's tasks)")
    g.set_defaults(func=_generate)

    r = bs.add_parser("run", help="run localizer(s) over TASKS_DIR and write a report to --out")
    r.add_argument("tasks_dir")
    r.add_argument("--localizer", "-l", action="append", required=True,
                   help="gt, click, replay or any registered backend; repeat for several")
    r.add_argument("--out", required=True, help="report directory (runs there are combined)")
    r.add_argument("--label", action="append", help="method name in the report, one per --localizer")
    r.add_argument("--sigma-px", type=float, default=3.0, help="click: operator noise sigma in px")
    r.add_argument("--seed", type=int, default=0, help="click: noise seed")
    r.add_argument("--replay-dir", help="replay: folder of <task_id>.png edited images")
    r.add_argument("--config", action="append", default=[], metavar="KEY=VALUE", help="backend keyword argument")
    r.add_argument("--workers", type=int, default=None, help="placement processes (default min(2, cores))")
    r.add_argument("--concurrency", type=int, default=8, help="model calls in flight (I/O-bound backends)")
    r.add_argument("--limit", type=int, default=None)
    r.add_argument("--no-progress", action="store_true")
    r.add_argument("--yaw", choices=("on", "off"), default="on",
                   help="refinement may turn the object (default on); off: translation only, methods named '<localizer> (yaw off)'")
    r.set_defaults(func=_run)

    rp = bs.add_parser("report", help="combine report directories into one report")
    rp.add_argument("report_dirs", nargs="+")
    rp.add_argument("--out", required=True)
    rp.set_defaults(func=_report)

    e = bs.add_parser("editsim", help="simulate editor outputs with labelled artifacts (a detector test instrument)")
    e.add_argument("tasks_dir")
    e.add_argument("--out", required=True, help="writes <out>/<artifact>/<task_id>.png and labels.json")
    e.add_argument("--artifacts", default=None, help="comma-separated subset (default: all)")
    e.add_argument("--seed", type=int, default=0, help="artifact RNG seed; also the click-noise seed of --dot-at click")
    e.add_argument("--dot-at", choices=("click", "gt"), default="click",
                   help="dot at the same task's simulated click (default; compare PE with the click run) or at the GT pixel")
    e.add_argument("--sigma-px", type=float, default=3.0, help="click noise (px) for --dot-at click; match the click run's --sigma-px")
    e.add_argument("--limit", type=int, default=None)
    e.add_argument("--evaluate", action="store_true", help="run the marker detector + placement, write editsim_report.*")
    e.add_argument("--click-report", default=None, help="report dir with a click run to compare PE with")
    e.add_argument("--workers", type=int, default=None)
    e.set_defaults(func=_editsim)

    rl = bs.add_parser("real", help="the real-depth benchmark: labelled targets on real RGB-D frames, PE / PS by category")
    rl.add_argument("--data", default=None, help="the real frames (default: ../shared/data/rgbd-real, or $AERMANI_SHARED_DATA/rgbd-real)")
    rl.add_argument("--targets", default=None, help="targets file (default: pipeline/bench/real_targets.json)")
    rl.add_argument("--method", "-m", action="append", default=None,
                    help="pixel (the target pixel, no edit) or an edit-simulator artefact; repeat (default: all)")
    rl.add_argument("--seed", type=int, default=0, help="edit-simulator seed")
    rl.add_argument("--limit", type=int, default=None)
    rl.add_argument("--out", default=None, help="write real_report.md, summary.json and results.jsonl here")
    rl.set_defaults(func=_real)

    sg = bs.add_parser("segment", help="object masks: a segmenter's IoU on the tasks' object views, and the placement it gives")
    sg.add_argument("tasks_dir")
    sg.add_argument("--backend", default="tabletop", help="segmenter (tabletop, sam-http, sam)")
    sg.add_argument("--mode", action="append", choices=("click", "box"), help="prompt(s) to simulate (default both)")
    sg.add_argument("--config", action="append", default=[], metavar="KEY=VALUE", help="segmenter keyword argument")
    sg.add_argument("--no-placement", action="store_true", help="skip the gt-mask vs segmented-mask placement check")
    sg.add_argument("--limit", type=int, default=None)
    sg.add_argument("--out", default=None, help="write segment_report.md and segment_results.json here")
    sg.set_defaults(func=_segment)


def _generate(args) -> int:
    from pipeline.bench.generate import GenConfig, generate_tasks
    from pipeline.bench.noise import StereoNoiseModel
    cfg = GenConfig(width=args.width, height=args.height)
    if args.no_noise:
        if args.sensor:
            raise SystemExit("--no-noise and --sensor exclude each other")
        cfg.noise = StereoNoiseModel.none()
    cfg.sensor = args.sensor
    idx = generate_tasks(args.out_dir, n=args.n, seed=args.seed, cfg=cfg, workers=args.workers, progress=True)
    print(f"wrote {idx['n']} tasks to {args.out_dir} ({idx['categories']}) in {idx['build_s']:.1f} s")
    return 0


def _run(args) -> int:
    from pipeline.bench.report import save_run, write_report
    from pipeline.bench.runner import RunSpec, run_benchmark
    from pipeline.bench.metrics import summarize
    labels = args.label or []
    if labels and len(labels) != len(args.localizer):
        raise SystemExit("give one --label per --localizer")
    base_cfg = key_values(args.config)
    for i, name in enumerate(args.localizer):
        cfg = dict(base_cfg)
        if name == "replay":
            if not args.replay_dir and "folder" not in cfg:
                raise SystemExit("replay needs --replay-dir DIR (a folder of <task_id>.png)")
            cfg.setdefault("folder", args.replay_dir)
        spec = RunSpec(localizer=name, label=labels[i] if labels else None, config=cfg,
                       sigma_px=args.sigma_px, seed=args.seed, yaw=args.yaw == "on")
        rows, meta = run_benchmark(args.tasks_dir, spec, out_dir=args.out, workers=args.workers,
                                   concurrency=args.concurrency, progress=not args.no_progress, limit=args.limit)
        save_run(args.out, rows, meta)
        s = summarize(rows)
        print(f"{spec.name}: n={s['n']} MPS={s['mps']:.1f}% PE mean={s['pe_mean_cm']} cm median={s['pe_median_cm']} cm "
              f"PS={s['ps']:.1f}% latency p50={s['latency_ms_p50']} ms wall={meta['wall_s']:.1f} s", file=sys.stderr)
    write_report(args.out)
    print(f"report: {args.out}/report.md, {args.out}/summary.json")
    return 0


def _report(args) -> int:
    from pipeline.bench.report import load_runs, save_run, write_report
    runs = load_runs(*args.report_dirs)
    for doc in runs.values():
        save_run(args.out, doc["rows"], doc["meta"])
    write_report(args.out)
    print(f"report: {args.out}/report.md ({len(runs)} methods)")
    return 0


def _editsim(args) -> int:
    from pipeline.bench.editsim import ARTIFACTS, evaluate_editsim, write_edits
    arts = args.artifacts.split(",") if args.artifacts else list(ARTIFACTS)
    unknown = [a for a in arts if a not in ARTIFACTS]
    if unknown:
        raise SystemExit(f"unknown artifact(s) {unknown}; known: {', '.join(ARTIFACTS)}")
    labels = write_edits(args.tasks_dir, args.out, arts, seed=args.seed, limit=args.limit, workers=args.workers,
                         dot_at=args.dot_at, click_sigma_px=args.sigma_px)
    print(f"wrote {len(labels)} edited images to {args.out}")
    if args.evaluate:
        rep = evaluate_editsim(args.tasks_dir, args.out, click_report=args.click_report, workers=args.workers)
        print(rep["markdown"])
    return 0


def _real_data(arg: str | None):
    import os
    from pathlib import Path
    if arg:
        return Path(arg)
    shared = os.environ.get("AERMANI_SHARED_DATA")
    if shared:
        return Path(shared) / "rgbd-real"
    return Path(__file__).resolve().parents[1].parent / "shared" / "data" / "rgbd-real"


def _real(args) -> int:
    import json
    from pathlib import Path
    from pipeline.bench.real import METHODS, TARGETS_FILE, real_markdown, run_real_benchmark, summarize_real
    data = _real_data(args.data)
    if not data.is_dir():
        raise SystemExit(f"real RGB-D frames not found at {data}: give --data DIR (or set AERMANI_SHARED_DATA)")
    methods = tuple(args.method or METHODS)
    unknown = [m for m in methods if m not in METHODS]
    if unknown:
        raise SystemExit(f"unknown method(s) {unknown}; known: {', '.join(METHODS)}")
    rows = run_real_benchmark(data, methods, args.targets or TARGETS_FILE, seed=args.seed, limit=args.limit,
                              progress=True)
    summary = summarize_real(rows)
    md = real_markdown(summary)
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "real_report.md").write_text(md + "\n")
        (out / "summary.json").write_text(json.dumps(summary, indent=1))
        (out / "results.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    print(md)
    return 0


def _segment(args) -> int:
    import json
    from pathlib import Path
    from pipeline.bench.segbench import evaluate_segmenter, markdown
    doc = evaluate_segmenter(args.tasks_dir, args.backend, modes=tuple(args.mode or ("click", "box")),
                             config=key_values(args.config), limit=args.limit, placement=not args.no_placement,
                             progress=True)
    md = markdown(doc)
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "segment_report.md").write_text(md)
        (out / "segment_results.json").write_text(json.dumps(doc, indent=1))
    print(md)
    return 0
