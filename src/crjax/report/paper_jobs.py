"""Everything the reproduction suite (`crjax.report.paper`) trains, as a list of jobs,
and the suite's training alone (`train_suite`): its datasets, then every job, with
nothing evaluated. This is what `crjax paper` runs over several processes (or with
`--train-only`); its evaluation stages then find every run trained.

The jobs are those `paper.run_paper` trains, in its order: the chosen runs
(`paper_stages.stage_runs`), the other learning rates of those whose learning rate is
chosen on validation (`paper_budget.stage_choice`), the budget study's other budgets
(`paper_budget`), and, when the budget study is on, the learning-rate experiment
(`paper_budget.stage_lr`) and the occupancy experiment (`paper_breakdown.train_occupied`).
Each carries the learning-curve probe its stage gives it, so a run trained here records
the same validation numbers as one trained by the suite."""
from __future__ import annotations

import dataclasses
import time
from pathlib import Path

from crjax.report import paper_breakdown, paper_budget, paper_domain
from crjax.report.paper_plan import RUNS, load_config, select_runs
from crjax.report.paper_stages import say, stage_data


@dataclasses.dataclass(frozen=True)
class Job:
    """One training run of the suite: its run directory, config and training data, and
    the test-frame count its learning-curve probe is made for (`suite_probe`)."""
    name: str
    workdir: Path
    config: object  # TrainConfig
    data: Path
    probe_frames: int


def training_jobs(out: Path, scale: str, runs, budgets, data: dict, frames: int) -> list[Job]:
    """The suite's training jobs (module docstring) for the chosen `runs` (names, None:
    all) and the budget study's `budgets`, on the datasets `data` ({key: directory},
    which must exist: the probes' frame counts are read from them)."""
    out = Path(out)
    chosen = select_runs(runs)
    jobs = [Job(r.name, out / "runs" / r.name, load_config(r, scale), Path(data[r.data]),
                frames) for r in chosen]
    noise = Path(data["noise"])
    nf = paper_domain.test_frames(noise, frames)
    for r in chosen:
        if r.name in paper_budget.LR_CHOICE:
            for name, (wd, cfg) in paper_budget.choice_runs(out, r.name,
                                                            load_config(r, scale)).items():
                jobs.append(Job(name, wd, cfg, Path(data[r.data]), nf))
    cls_cfg = load_config(RUNS[0], scale)
    for wd, cfg in paper_budget.budget_runs(out, cls_cfg, budgets).values():
        jobs.append(Job(wd.name, wd, cfg, noise, nf))
    if budgets:
        bases = {r.name: (load_config(r, scale), Path(data[r.data])) for r in chosen
                 if r.name in paper_budget.LR_RUNS}
        for wd, cfg, data_dir in paper_budget.lr_runs(out, bases).values():
            jobs.append(Job(wd.name, wd, cfg, data_dir, nf))
        wd, cfg = paper_breakdown.occupied_run(out, cls_cfg)
        jobs.append(Job(wd.name, wd, cfg, noise, nf))
    seen, unique = set(), []
    for j in jobs:  # the budget equal to the main config's own steps is the cls run
        if j.workdir not in seen:
            seen.add(j.workdir)
            unique.append(j)
    return unique


def train_suite(out: str | Path, *, scale: str, frames: int, grid: int, homes: str,
                runs, budgets, progress: bool) -> dict[str, float]:
    """Generate the suite's datasets and train (or resume) every job that has not
    finished (no final.json), evaluating nothing; returns {what: seconds} of the data
    stage and of each job trained. Every process of a multi-process run calls it with
    the same arguments."""
    from crjax.train import train_and_evaluate

    out = Path(out)
    t0 = time.perf_counter()
    data = stage_data(out, scale, progress, homes)
    took = {"data": time.perf_counter() - t0}
    for job in training_jobs(out, scale, runs, budgets, data, frames):
        if (job.workdir / "final.json").is_file():
            continue
        say(f"train {job.name} ({job.workdir})")
        t0 = time.perf_counter()
        train_and_evaluate(job.config, job.data, job.workdir, progress=progress,
                           probe=paper_budget.suite_probe(job.config, job.data,
                                                          job.probe_frames, grid))
        took[f"train {job.name}"] = time.perf_counter() - t0
    return took
