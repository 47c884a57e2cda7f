"""The stages of the reproduction suite (`crjax.report.paper`) that make its results,
each resumable (what exists is kept): the datasets and their statistics, training and
evaluating every run, the simulated-depthmap baseline, and collecting what exists for a
report of a partial run."""
from __future__ import annotations

import json
import time
from pathlib import Path

from crjax.report import paper_breakdown, paper_domain
from crjax.report.paper_plan import EGO_RUNS, RUNS, data_specs, load_config


def say(msg: str) -> None:
    """Print a line of the suite's progress (in a multi-process run, process 0 alone)."""
    from crjax import cluster

    if cluster.is_main():
        print(f"[paper {time.strftime('%H:%M:%S')}] {msg}", flush=True)


def stage_data(out: Path, scale: str, progress: bool, homes: str = "gibson") -> dict[str, Path]:
    from crjax.datasets.dataset import DatasetError, generate, load_manifest

    paths = {}
    for key, spec in data_specs(scale, homes).items():
        d = out / "data" / key
        if (d / "manifest.json").is_file():
            have = load_manifest(d).get("homes", "compact")
            if have != homes:
                raise DatasetError(f"{out} holds a suite on the {have!r} homes; run the "
                                   f"{homes!r} homes into another output directory")
        say(f"data {key}")
        paths[key] = generate(d, progress=progress, **spec)
    return paths


def stage_stats(out: Path, data: dict, frames: int, progress: bool) -> dict:
    """Evaluation-square statistics (`crjax.report.stats`) of every dataset of the suite: all
    splits of the noisy dataset (the one every method is scored on), the test split of
    the others; report/stats.json, stats.md, df_hist.png. Kept once written, unless it
    lacks a statistic of `stats.FIELDS` (written by an older crjax)."""
    from crjax.report import stats

    f = out / "report" / "stats.json"
    if f.is_file():
        old = json.loads(f.read_text())
        if all(k in col for col in old.values() for k, _, _ in stats.FIELDS):
            return old
    cols = {}
    for key, d in data.items():
        s = stats.dataset_stats(d, splits=None if key == "noise" else ["test"],
                                frames=frames, progress=progress)
        cols.update({f"{key} {split}": v for split, v in s.items()})
    stats.write(cols, out / "report")
    return cols


def stage_runs(out: Path, scale: str, data: dict, runs, frames: int, grid: int,
               progress: bool, timing: dict, save_timing) -> dict:
    """Train (or resume) and evaluate each run in turn, so partial results accumulate."""
    from crjax.evaluate.run import current_result, evaluate_run
    from crjax.report.paper_budget import suite_probe
    from crjax.train import train_and_evaluate

    res = {}
    for r in runs:
        wd = out / "runs" / r.name
        if not (wd / "final.json").is_file():
            say(f"train {r.name} ({r.config} on {r.data})")
            t0 = time.perf_counter()
            cfg = load_config(r, scale)
            train_and_evaluate(cfg, data[r.data], wd, progress=progress,
                               probe=suite_probe(cfg, data[r.data], frames, grid))
            timing[f"train {r.name}"] = (timing.get(f"train {r.name}", 0.0)
                                         + time.perf_counter() - t0)
            save_timing()
        f = wd / "eval" / "test_metrics.json"
        test_data = data["ego"] if r.data == "ego" else data["noise"]
        if f.is_file():
            old = json.loads(f.read_text())
            if current_result(old, paper_domain.test_frames(test_data, frames), grid):
                res[r.name] = old
                continue
            say(f"{r.name}: its evaluation predates the current calibration rules or was "
                 "made on other frames or another grid; redoing it")
        say(f"evaluate {r.name}")
        t0 = time.perf_counter()
        res[r.name] = evaluate_run(wd, test_data, frames=frames, grid=grid, progress=progress,
                                   calibration_data=test_data)  # noise-free runs: its choices
        timing[f"eval {r.name}"] = time.perf_counter() - t0
        save_timing()
    return res


def collect(out: Path) -> dict:
    """The evaluation results that exist so far (for a report of a partial run)."""
    res = {}
    for r in RUNS + EGO_RUNS:
        f = out / "runs" / r.name / "eval" / "test_metrics.json"
        if f.is_file():
            res[r.name] = json.loads(f.read_text())
    f = out / "report" / "depthmap_metrics.json"
    if f.is_file():
        res["depthmap"] = json.loads(f.read_text())
    return res


def stage_depthmap(out: Path, scale: str, data: dict, frames: int, grid: int,
                   progress: bool) -> dict:
    from crjax.evaluate.run import evaluate_depthmap

    f = out / "report" / "depthmap_metrics.json"
    if f.is_file():
        return json.loads(f.read_text())
    say("evaluate the simulated-depthmap baseline")
    cfg = load_config(RUNS[0], scale)  # the remote camera and square (cls)
    return evaluate_depthmap(data["noise"], camera=cfg.camera, replay=cfg.replay_config(),
                             frames=frames, grid=grid, out=f, progress=progress)


def existing_results(out: Path, main_steps: int, budgets, frames: int, progress: bool):
    """(results, data dirs, budget study, LR experiment, stats, breakdowns) that exist in
    `out`, for a report of a partial run (only the stats are computed, if missing)."""
    from crjax.report import paper_budget

    data = {k: out / "data" / k for k in ("noise", "nonoise", "ego")}
    have = all((d / "manifest.json").is_file() for d in data.values())
    return (collect(out), data, paper_budget.collect(out, main_steps, budgets),
            paper_budget.lr_result(out), stage_stats(out, data, frames, progress) if have
            else None, paper_breakdown.existing(out))
