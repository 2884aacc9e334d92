import argparse
import json

from cli import bench


def test_bench_cli_generate_and_run(tmp_path, capsys):
    p = argparse.ArgumentParser()
    sub = p.add_subparsers(dest="command")
    bench.register(sub)
    tasks = tmp_path / "tasks"
    args = p.parse_args(["bench", "generate", str(tasks), "--n", "4", "--seed", "1", "--width", "320", "--height", "240",
                         "--workers", "1"])
    assert args.func(args) == 0
    out = tmp_path / "rep"
    args = p.parse_args(["bench", "run", str(tasks), "--localizer", "gt", "--out", str(out), "--workers", "1", "--no-progress"])
    assert args.func(args) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["gt"]["n"] == 4


def test_bench_cli_editsim_dot_at_and_evaluate(tiny_set, tmp_path, capsys):
    p = argparse.ArgumentParser()
    sub = p.add_subparsers(dest="command")
    bench.register(sub)
    out = tmp_path / "edits"
    args = p.parse_args(["bench", "editsim", str(tiny_set), "--out", str(out), "--artifacts", "clean,no_dot",
                         "--dot-at", "gt", "--workers", "1", "--evaluate"])
    assert args.func(args) == 0
    labels = json.loads((out / "labels.json").read_text())
    assert labels["dot_at"] == "gt" and {lab["artifact"] for lab in labels["labels"]} == {"clean", "no_dot"}
    assert (out / "editsim_report.md").is_file() and "no_dot" in capsys.readouterr().out


def test_bench_cli_run_scores_an_orientation_task_with_yaw_on_and_off(tmp_path):
    from pipeline.bench.generate import generate_task
    from pipeline.task import save_task
    save_task(generate_task(101, 0, "orientation"), tmp_path / "tasks" / "101-orientation")
    p = argparse.ArgumentParser()
    bench.register(p.add_subparsers(dest="command"))
    out = tmp_path / "rep"
    for yaw in ("on", "off"):
        args = p.parse_args(["bench", "run", str(tmp_path / "tasks"), "-l", "gt", "--out", str(out), "--workers", "1",
                             "--no-progress", "--yaw", yaw])
        assert args.func(args) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["gt"]["ps"] == 100.0 and s["gt (yaw off)"]["ps"] == 0.0
    rows = {json.loads(x)["localizer"]: json.loads(x) for x in (out / "results.jsonl").read_text().splitlines()}
    assert rows["gt"]["yaw_ok"] and rows["gt"]["yaw_err_deg"] == 0.0 and abs(rows["gt"]["turn_deg"]) > 30
    assert "Orientation" in (out / "report.md").read_text()
