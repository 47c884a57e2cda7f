"""`make paper` / `crjax paper OUT`: the whole reduced-scale reproduction suite.

    crjax paper OUT [--scale cpu|paper|tiny] [--homes gibson|compact] [--frames 256]

Stages, each resumable (a finished stage's outputs are kept; training resumes from its
latest checkpoint; re-running the command continues where it stopped):

1. data: three datasets of procedural homes of one preset (`--homes`, default gibson;
   360/35/35 scenes, 10 walks x 500 steps): `noise` (ANS actuation noise, the paper's
   default), `nonoise` (exact motion) and `ego` (ANS noise, +/-45 degree turns, for the
   egocentric model); then their evaluation-square statistics (`crjax.report.stats`).
2. training: every Table 1 variant that the simulator can produce (RUNS: the remote
   models, free space, supervised, and the monocular depth network of the predicted-
   depthmap baseline), from the configs of experiments/configs/<scale>/, plus the two
   egocentric models; each records its decoded validation DF MAE at every evaluation.
3. evaluation on the test split of the noisy dataset (the same frames for every
   method; ground truth comes from the scenes): `crjax.evaluate.run.evaluate_run`, and
   the analytical depthmap baseline.
4. the budget study of the main method (`crjax.report.paper_budget`), and where the main
   runs' DF error comes from (`crjax.report.paper_breakdown`).
5. tables: Table 1, the egocentric table and the echolocation table (`paper_echo`) as
   Markdown and CSV, the published numbers
   beside ours, the main method's goals against the trivial baselines and the trend
   statements, each with a paired bootstrap interval over the shared test frames.
6. topography (AUROC of "same location type" from predicted P(t | alpha)), figures 2-7,
   the learning curves and the budget study (PNG).

Everything lands in OUT: data/, runs/<name>/, report/ (README.md, table1.md/.csv,
egocentric.md/.csv, stats.md/.json, topography.json, fig*.png, budget.png,
learning_curves.png, df_hist.png, timing.json).

Scales carry their evaluation grid: `cpu` uses experiments/configs/cpu (at most 4 hours
on a 2-core CPU), `paper` experiments/configs/paper (the paper's network sizes and
epochs, for a GPU), `tiny` is a smoke test (minutes, a 16 x 16 grid).

The suite is in modules of one idea each: `paper_plan` (runs, scales, datasets, configs),
`paper_stages` (datasets, training, evaluation), `paper_budget`, `paper_breakdown`,
`paper_domain`, `paper_figures` (the studies and figures), `paper_tables` (tables, goals,
trends), `paper_report` (the README) and `paper_jobs` (everything the suite trains);
this module runs them in order (`run_paper`), or the datasets and training alone
(`train_paper`: what every process of a multi-process `crjax paper` runs before process
0 evaluates), and re-exports the names its callers use.
"""
from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path
from typing import Any

from crjax.atomic import atomic_write_bytes
from crjax.report import (
    paper_breakdown,
    paper_budget,
    paper_domain,
    paper_echo,
    paper_jobs,
    paper_scaled,
)
from crjax.report.paper_plan import (  # noqa: F401
    EGO_RUNS,
    PUBLISHED,
    PUBLISHED_CHANCE_MAE,
    RUNS,
    SCALES,
    TABLE1_ORDER,
    Run,
    Scale,
    check_scale,
    data_specs,
    load_config,
    scaled,
    select_runs,
)
from crjax.report.paper_report import curves_figure, write_report
from crjax.report.paper_stages import (  # noqa: F401
    collect,
    existing_results,
    say,
    stage_data,
    stage_depthmap,
    stage_runs,
    stage_stats,
)
from crjax.report.paper_tables import (  # noqa: F401
    GOALS,
    TOPO_GOAL,
    compare,
    ego_table,
    goals,
    table1,
    trends,
    write_tables,
)


def _json_bytes(obj) -> bytes:
    return (json.dumps(obj, indent=1, sort_keys=True, default=float) + "\n").encode()


class _Timing:
    """The wall time of each stage, summed over sessions, in report/timing.json."""

    def __init__(self, path: Path):
        self.path = path
        self.values = json.loads(path.read_text()) if path.is_file() else {}

    def save(self) -> None:
        atomic_write_bytes(self.path, _json_bytes(self.values))

    def timed(self, name: str, fn):
        t0 = time.perf_counter()
        v = fn()
        self.values[name] = self.values.get(name, 0.0) + time.perf_counter() - t0
        self.save()
        return v


@dataclasses.dataclass
class _Results:
    """What the stages produced (or what exists, for a report of a partial run)."""
    res: dict
    data: dict
    budget: Any
    lr: Any
    stats: Any
    breakdown: Any
    headings: Any
    budget_detail: Any


def _run_stages(out: Path, scale: str, chosen, frames: int, grid: int, homes: str,
                budgets, cls_cfg, progress: bool, timing: _Timing) -> _Results:
    """Datasets, statistics, every run, the depthmap baseline, the budget study and LR
    experiment, the error breakdown and the heading information, each timed."""
    timed = timing.timed
    data = timed("data", lambda: stage_data(out, scale, progress, homes))
    stats_res = timed("stats", lambda: stage_stats(out, data, frames, progress))
    res = stage_runs(out, scale, data, chosen, frames, grid, progress, timing.values,
                     timing.save)
    nf = paper_domain.test_frames(data["noise"], frames)  # what evaluations are checked for
    choice = {r.name: (load_config(r, scale), data[r.data]) for r in chosen
              if r.name in paper_budget.LR_CHOICE}
    res = timed("learning-rate choice", lambda: paper_budget.stage_choice(
        out, res, choice, data["noise"], nf, grid, progress, say))
    res["depthmap"] = timed("depthmap", lambda: stage_depthmap(out, scale, data, frames,
                                                               grid, progress))
    budget_res = timed("budget study", lambda: paper_budget.stage_budget(
        out, cls_cfg, data["noise"], budgets, nf, grid, progress, say))
    bases = {r.name: (load_config(r, scale), data[r.data]) for r in chosen
             if r.name in paper_budget.LR_RUNS}
    lr_res = (timed("learning-rate experiment", lambda: paper_budget.stage_lr(
        out, bases, data["noise"], nf, grid, progress, say)) if budgets else None)
    breakdown = timed("error breakdown", lambda: paper_breakdown.stage(
        out, res, data["noise"], nf, grid, say, cls_cfg if budgets else None,
        progress))
    timed("action information", lambda: paper_echo.action_stage(res, data["ego"], say))
    heads = timed("heading information", lambda: paper_breakdown.headings(
        out, res, data["noise"], say, nf, grid))
    detail = timed("budget study breakdown", lambda: paper_breakdown.budget_stage(
        out, cls_cfg, budget_res, data["noise"], nf, grid, say))
    return _Results(res, data, budget_res, lr_res, stats_res, breakdown, heads, detail)


def _existing(out: Path, budgets, frames: int, cls_cfg, progress: bool) -> _Results:
    res, data, budget_res, lr_res, stats_res, breakdown = existing_results(
        out, cls_cfg.steps, budgets, frames, progress)
    return _Results(paper_budget.existing_choice(out, res), data, budget_res, lr_res,
                    stats_res, breakdown, paper_breakdown.existing_headings(out),
                    paper_breakdown.existing_budget(out, budget_res))


def _on_other(out: Path, r: _Results, other: Path | None, report_only: bool, frames: int,
              grid: int, cls_cfg, progress: bool, timing: _Timing):
    """The Table 1 runs' results on another dataset's test split (None without one)."""
    if other is None:
        return None
    if report_only:
        return paper_domain.collect(out, RUNS, r.data, other)
    return timing.timed(f"on {other.name}", lambda: paper_domain.stage(
        out, RUNS, r.res, r.data, other, frames, grid, cls_cfg.camera,
        cls_cfg.replay_config(), progress, say))


def _figures(out: Path, r: _Results, frames: int, progress: bool, timing: _Timing):
    """(topography, figure paths) once the noisy dataset exists."""
    if not (out / "data" / "noise" / "manifest.json").is_file():
        return None, []
    from crjax.report import paper_figures

    topo = timing.timed("topography", lambda: paper_figures.topography_stage(
        out, r.data, frames, progress))
    figs = timing.timed("figures", lambda: paper_figures.figures_stage(
        out, r.data, r.res, progress))
    return topo, figs


def _extra(out: Path, rep: Path, r: _Results, homes: str, budgets, cls_cfg, other_res,
           other: Path | None, figures: bool) -> dict:
    """The report's inputs beyond the tables (`paper_report.write_report`)."""
    extra = {"homes": homes, "stats": r.stats, "budget": r.budget, "budgets": budgets,
             "budget_detail": r.budget_detail,
             "breakdown": r.breakdown, "headings": r.headings,
             "main_steps": cls_cfg.steps,
             "lr": r.lr or {}, "lr_lines": paper_budget.lr_lines(out, r.res, r.lr),
             "other_lines": paper_domain.report_lines(other_res or {}, other) if other else []}
    if figures:
        extra["curves"] = curves_figure(out, rep / "learning_curves.png")
        if r.budget:
            extra["budget_png"] = paper_budget.figure(out, r.budget, cls_cfg.steps,
                                                      rep / "budget.png")
    return extra


def _checked(scale: str, grid: int | None, homes: str, budgets, runs, factor: int = 1):
    """(grid, budgets, chosen runs) of the suite's arguments, with their defaults, for
    `scale` at `factor` times its steps; `ValueError` (or `ConfigError`) naming a bad
    one, before anything runs."""
    from crjax.scene.procedural import home_style

    scale = scaled(scale, paper_scaled.check_factor(factor))
    grid = check_scale(scale, grid)
    home_style(homes)
    chosen = select_runs(runs)
    return grid, paper_budget.BUDGETS.get(scale, ()) if budgets is None else tuple(budgets), chosen


def train_paper(out: str | Path, *, scale: str = "cpu", frames: int = 256,
                grid: int | None = None, homes: str = "gibson", progress: bool = True,
                budgets: tuple[int, ...] | None = None,
                runs: tuple[str, ...] | None = None, budget_scale: int = 1) -> None:
    """The suite's datasets and training alone, nothing evaluated
    (`paper_jobs.train_suite`; the arguments as `run_paper` takes them): what every
    process of a multi-process `crjax paper` runs before process 0 evaluates. Process 0
    adds the stage times to report/timing.json."""
    from crjax import cluster

    grid, budgets, _ = _checked(scale, grid, homes, budgets, runs, budget_scale)
    out, scale = paper_scaled.prepare(out, scale, budget_scale)
    took = paper_jobs.train_suite(out, scale=scale, frames=frames, grid=grid, homes=homes,
                                  runs=runs, budgets=budgets, progress=progress)
    if cluster.is_main():
        rep = Path(out) / "report"
        rep.mkdir(parents=True, exist_ok=True)
        timing = _Timing(rep / "timing.json")
        for k, v in took.items():
            timing.values[k] = timing.values.get(k, 0.0) + v
        timing.save()


def run_paper(out: str | Path, *, scale: str = "cpu", frames: int = 256,
              grid: int | None = None, homes: str = "gibson", progress: bool = True,
              figures: bool = True, report_only: bool = False,
              budgets: tuple[int, ...] | None = None,
              runs: tuple[str, ...] | None = None, other_test=None,
              budget_scale: int = 1) -> Path:
    """Run (or resume) the whole suite into `out`; returns the report directory.
    grid: the evaluation grid (default the scale's: 64, tiny 16). homes: the procedural
    home preset of every dataset. budgets: the step budgets of the budget study
    (default `paper_budget.BUDGETS[scale]`; () skips it). runs: train and evaluate only
    these runs (names of RUNS and EGO_RUNS; default all; "cls" is always needed, the
    budget study, topography and figures build on it); the report names the rest as
    missing. report_only: rebuild the report from the results that exist (a partial
    run). other_test: another dataset (e.g. of imported scenes) whose test split every
    Table 1 run is also scored on (`paper_domain`: two more columns). budget_scale: run
    the suite at this many times every run's steps, in OUT/x<budget_scale> on OUT's
    datasets (`paper_scaled`; no budget study unless `budgets` are given); its report
    compares the trends with the suite's in OUT."""
    grid, budgets, chosen = _checked(scale, grid, homes, budgets, runs, budget_scale)
    other = None if other_test is None else Path(other_test)
    if other is not None:
        paper_domain.check(other)
    base = Path(out)
    out, scale = paper_scaled.prepare(base, scale, budget_scale)
    rep = out / "report"
    rep.mkdir(parents=True, exist_ok=True)
    timing = _Timing(rep / "timing.json")
    cls_cfg = load_config(RUNS[0], scale)
    r = (_existing(out, budgets, frames, cls_cfg, progress) if report_only else
         _run_stages(out, scale, chosen, frames, grid, homes, budgets, cls_cfg, progress,
                     timing))
    other_res = _on_other(out, r, other, report_only, frames, grid, cls_cfg, progress, timing)
    md1, md2 = write_tables(rep, r.res, other_res, other)
    md2 = md2 + "\n\n" + paper_echo.write_echo(rep, r.res)
    statements = trends(r.res)
    topo, figs = _figures(out, r, frames, progress, timing) if figures else (None, [])
    missing = [x.name for x in RUNS + EGO_RUNS if x.name not in r.res]
    extra = _extra(out, rep, r, homes, budgets, cls_cfg, other_res, other, figures)
    if budget_scale > 1:
        extra["scaled_lines"] = paper_scaled.report_lines(base, out, scale, r.res, rep)
    write_report(rep, scale, md1, md2, statements, r.res, topo, figs, timing.values, missing,
                 grid, extra)
    total = sum(v for v in timing.values.values() if isinstance(v, (int, float)))
    say(f"report: {rep / 'README.md'} (stages took {total / 3600:.2f} h in all)")
    return rep
