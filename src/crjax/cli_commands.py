"""The subcommands of the command line (`crjax.cli` parses the arguments and dispatches
to them): each `cmd_*` takes the parsed arguments and returns the exit status; user-facing
errors are `CLIError`s (and the other `expected_errors`), which `crjax.cli.main` prints as
one `error: ...` line with exit status 2."""
from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Sequence


class CLIError(Exception):
    """A user-facing error of the command line (printed as `error: ...`, exit 2)."""


def expected_errors() -> tuple[type[BaseException], ...]:
    from crjax.config import ConfigError
    from crjax.datasets.dataset import DatasetError

    from .evaluate.run import EvalError
    from .scene.core import SceneError
    from .train.loop import TrainError

    return (ConfigError, SceneError, DatasetError, TrainError, EvalError, CLIError)


def walk_config(args):
    import dataclasses

    from .config import AgentConfig, WalkConfig

    agent = AgentConfig(noise=getattr(args, "noise", "ans"))
    if getattr(args, "egocentric", False):
        agent = dataclasses.replace(agent, turn_deg=45.0)
    elif getattr(args, "turn_deg", None) is not None:
        agent = dataclasses.replace(agent, turn_deg=args.turn_deg)
    return WalkConfig(steps=args.steps, walks_per_scene=args.walks, agent=agent)


def _generate(out, splits, args, *, force, images=False, **own):
    """`dataset.generate` with the walk arguments of `args`; own: `crjax data`'s scene
    source (scenes, val_frac, test_frac)."""
    from crjax.datasets.dataset import generate

    return generate(out, splits=splits, grid=args.grid, cell=args.cell,
                    config=walk_config(args), seed=args.seed, images=images, force=force,
                    progress=not args.no_progress, scenes_per_chunk=args.scenes_per_chunk,
                    **({"homes": args.homes} if getattr(args, "homes", None) else {}), **own)


def data_splits(args) -> dict[str, int]:
    """The procedural scene counts of `crjax data`: as given, else the paper's 360/35/35
    (none with --scenes)."""
    from crjax.datasets.dataset import DEFAULT_SPLITS

    given = {k: getattr(args, k) for k in ("train", "val", "test")}
    if all(v is None for v in given.values()):
        return {} if args.scenes else dict(DEFAULT_SPLITS)
    return {k: 0 if v is None and args.scenes else DEFAULT_SPLITS[k] if v is None else v
            for k, v in given.items()}


def _images_note(args, splits: dict) -> None:
    """Warn how many RGB-D frames `crjax data --images` stores."""
    from .config import CameraConfig

    cam = CameraConfig()
    frames = max(sum(splits.values()), 0) * args.walks * args.steps
    gb = frames * cam.width * cam.height * 5 / 1e9
    what = (f"{frames:,} RGB-D frames (~{gb:.1f} GB before compression)" if not args.scenes
            else f"{args.walks * args.steps:,} RGB-D frames per scene (~"
                 f"{args.walks * args.steps * cam.width * cam.height * 5 / 1e9:.2f} GB)")
    print(f"note: --images stores {what}; they can instead be re-rendered exactly from "
          f"scene + pose (crjax.datasets.dataset.render_walks)", file=sys.stderr)


def _data_summary(out, seconds: float) -> None:
    """What `crjax data` wrote, and a note on empty splits."""
    from crjax.datasets.dataset import load_manifest, split_counts

    m = load_manifest(out)
    n = sum(s["num_scenes"] for s in m["splits"].values())
    size = sum(f["bytes"] for f in m["files"].values())
    counts = split_counts(m)
    print(f"wrote {out}: {n} scenes ({counts}) on a {m['grid'][0]}x{m['grid'][1]} grid, "
          f"{m['walks_per_scene']} walks x {m['steps']} steps each, "
          f"{size / 1e6:.1f} MB in {seconds:.1f} s")
    empty = [k for k, v in m["splits"].items() if v["num_scenes"] == 0]
    if empty:
        print(f"note: no scenes in {', '.join(empty)}; `crjax train` needs train and val "
              f"scenes, `crjax eval` those of the split it scores", file=sys.stderr)


def cmd_data(args) -> int:
    import time

    t0 = time.perf_counter()
    from . import cluster

    splits = data_splits(args)
    if args.images and args.walks > 0 and args.steps > 0 and cluster.is_main():
        _images_note(args, splits)
    try:
        own = {} if args.scenes is None else dict(
            scenes=args.scenes, val_frac=args.val_frac, test_frac=args.test_frac)
        out = _generate(args.out, splits, args, force=args.force, images=args.images, **own)
    except KeyboardInterrupt:
        print(f"interrupted; run the same command again to resume ({args.out})",
              file=sys.stderr)
        return 130
    if cluster.is_main():  # process 0 reports for all
        _data_summary(out, time.perf_counter() - t0)
    return 0


def cmd_stats(args) -> int:
    from crjax.report import stats

    if args.frames < 1:
        raise CLIError(f"--frames must be >= 1, got {args.frames}")
    if args.grid < 1:
        raise CLIError(f"--grid must be >= 1, got {args.grid}")
    out = Path(args.out) if args.out else Path("out") / "stats" / Path(args.data).resolve().name
    if (out / "stats.json").exists() and not args.force:
        raise CLIError(f"{out} already holds statistics; pass --force to overwrite them")
    res = stats.dataset_stats(args.data, splits=args.split, frames=args.frames,
                              seed=args.seed, n=args.grid, progress=not args.no_progress)
    print(stats.format_table(res))
    for p in stats.write(res, out).values():
        print(f"wrote {p}")
    return 0


def cmd_train(args) -> int:
    from .train import TrainConfig, train_and_evaluate

    cfg = TrainConfig.load(args.config, steps=args.steps)
    workdir = args.workdir or str(Path("out") / "train" / Path(args.config).stem)
    from .evaluate.run import val_probe

    try:
        if args.stop_after is not None and args.stop_after < 1:
            raise CLIError(f"--stop-after must be >= 1, got {args.stop_after}")
        summary = train_and_evaluate(cfg, args.data, workdir, force=args.force,
                                     progress=not args.no_progress,
                                     stop_after=args.stop_after,
                                     probe=val_probe(cfg, args.data))
    except KeyboardInterrupt:
        print(f"interrupted; run the same command again to resume from the latest "
              f"checkpoint in {workdir}", file=sys.stderr)
        return 130
    from crjax.report import plots

    from . import cluster
    from .train.loop import METRICS_FILE

    if not cluster.is_main():  # process 0 reports for all
        return 0
    png = plots.training_curves(Path(workdir) / METRICS_FILE, Path(workdir) / "training.png",
                                title=f"{Path(args.config).stem}")
    print(_train_summary(summary, workdir))
    print(f"wrote {png}")
    return 0


def cmd_eval(args) -> int:
    from .evaluate.run import evaluate_run, format_table

    res = evaluate_run(args.workdir, args.data, split=args.split, frames=args.frames,
                       grid=args.grid, headings=args.headings, seed=args.seed,
                       recalibrate=args.recalibrate, progress=not args.no_progress,
                       calibration_data=args.calibration_data)
    from .evaluate.versus import versus_baselines

    print(format_table(res))
    print(versus_baselines(res))
    return 0


def cmd_breakdown(args) -> int:
    import json
    from pathlib import Path

    from .atomic import atomic_write_bytes
    from .evaluate.breakdown import error_breakdown, format_breakdown
    from .evaluate.run import EVAL_DIR

    if args.split not in ("train", "val", "test"):
        raise CLIError(f"unknown split {args.split!r}; expected train, val or test")
    res = error_breakdown(args.workdir, args.data, split=args.split, frames=args.frames,
                          grid=args.grid, headings=args.headings, seed=args.seed)
    out = Path(args.workdir) / EVAL_DIR / f"breakdown_{args.split}.json"
    atomic_write_bytes(out, (json.dumps(res, indent=1) + "\n").encode())
    print(format_breakdown(res))
    print(f"written: {out}")
    return 0


def _paper_budgets(text: str | None):
    if text is None:
        return None
    try:
        budgets = () if text == "none" else tuple(int(v) for v in text.split(","))
    except ValueError:
        raise CLIError(f"--budgets must be N,N,... or 'none' (got {text!r})") from None
    if any(b < 1 for b in budgets):
        raise CLIError(f"--budgets must be positive step counts (got {text!r})")
    return budgets


def _evaluate_alone(args) -> int:
    """After the processes of a multi-process run have trained the suite: they leave the
    run, and process 0 runs `crjax paper` with the same arguments as one process of its
    own, on every core of its machine (it finds every run trained, and evaluates)."""
    import subprocess

    from . import cluster
    from .hostflags import GIVEN

    rank = cluster.process_index()
    cluster.finish()
    if rank != 0:
        print(f"process {rank}: the suite is trained; process 0 evaluates it and writes "
              f"the report", flush=True)
        return 0
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    if GIVEN is not None:
        env["XLA_FLAGS"] = GIVEN
    cmd = [sys.executable, "-m", "crjax", *args.alone_argv]
    print(f"process 0: the suite is trained; evaluating it in one process: crjax "
          f"{' '.join(args.alone_argv)}", flush=True)
    cluster.unpin()  # the child inherits this thread's cores: all of the machine's
    return subprocess.run(cmd, env=env).returncode


def cmd_paper(args) -> int:
    from crjax.report.paper import run_paper, train_paper

    from . import cluster

    kw = dict(scale=args.scale, frames=args.frames, grid=args.grid, homes=args.homes,
              progress=not args.no_progress, budgets=_paper_budgets(args.budgets),
              runs=None if args.runs is None else tuple(args.runs.split(",")),
              budget_scale=args.budget_scale)
    many = cluster.joined() is not None
    if args.train_only and args.report_only:
        raise CLIError("--train-only and --report-only exclude each other")
    try:
        if (args.train_only or many) and not args.report_only:
            if args.other_test is not None:  # what the evaluation takes, before training
                from crjax.report import paper_domain

                paper_domain.check(Path(args.other_test))
            train_paper(args.out, **kw)
        if args.train_only:
            if cluster.is_main():
                print(f"trained; `crjax paper {args.out}` with the same options in one "
                      f"process evaluates and writes the report")
            return 0
        if many:
            return _evaluate_alone(args)
        rep = run_paper(args.out, report_only=args.report_only, other_test=args.other_test,
                        figures=not args.no_figures, **kw)
    except ValueError as e:
        if isinstance(e, expected_errors()):
            raise
        raise CLIError(str(e)) from None
    except KeyboardInterrupt:
        print(f"interrupted; run the same command again to resume ({args.out})",
              file=sys.stderr)
        return 130
    print(f"report: {rep / 'README.md'}")
    return 0


def _train_summary(summary: dict, workdir) -> str:
    v = summary.get("val", {})
    lines = [f"trained {summary['step']} steps in {summary['train_seconds']:.0f} s "
             f"on {summary['devices']} device(s); run directory {workdir}"]
    if summary.get("already_trained"):
        lines[0] = f"already trained: {lines[0]} (its final.json; nothing was run again)"
    if v:
        lines.append(f"validation: loss {v['loss']:.4f} on {v['samples']:.0f} samples")
    if "nll" in v:
        verdict = "beats" if v["nll"] < v["prior_nll"] else "does NOT beat"
        lines.append(f"validation NLL {v['nll']:.4f} vs label-frequency prior "
                     f"{v['prior_nll']:.4f} on the same points: the model {verdict} the prior")
    return "\n".join(lines)


def _refuse_existing(path: str, force: bool) -> None:
    if os.path.lexists(path) and not force:
        raise CLIError(f"{path} exists; pass --force to overwrite it")
    if os.path.isdir(path):
        raise CLIError(f"{path} is a directory")


def cmd_scene_export(args) -> int:
    from crjax.datasets.dataset import check_grid

    from .scene import procedural
    from .scene.export import export_glb

    _refuse_existing(args.out, args.force)
    if not (args.cell > 0):
        raise CLIError(f"--cell must be a positive number of metres, got {args.cell}")
    try:
        style = procedural.home_style(args.homes)
    except ValueError as e:
        raise CLIError(str(e)) from None
    grid = check_grid(style.grid if args.grid is None else args.grid, args.cell)
    if args.split not in procedural.SPLITS:
        raise CLIError(f"unknown split {args.split!r}; expected one of "
                       f"{', '.join(procedural.SPLITS)}")
    if args.seed < 0:
        raise CLIError(f"--seed must be >= 0, got {args.seed}")
    try:
        seed = procedural.split_seeds(args.split, 1, start=args.seed)[0]
    except ValueError as e:
        raise CLIError(str(e)) from None
    scene = procedural.procedural_scene(seed, grid=grid, cell=args.cell, homes=style)
    export_glb(scene, args.out)
    print(f"wrote {args.out}: {args.split} {style.name} home {args.seed} (procedural seed {seed}), "
          f"grid {grid[0]}x{grid[1]} at {args.cell} m")
    return 0


def cmd_scene_import(args) -> int:
    import numpy as np

    from crjax.datasets.dataset import save_scene

    from .scene.mesh import explain, import_mesh

    _refuse_existing(args.out, args.force)
    if not args.out.endswith(".npz"):
        raise CLIError(f"output must be a .npz file, got {args.out}")
    kw = {"cell": args.cell, "up_axis": args.up_axis, "level": args.level,
          "subcells": args.subcells}
    if args.grid is not None:
        kw["grid"] = args.grid
    scene, info = import_mesh(args.mesh, **kw)
    save_scene(scene, args.out, info=info)
    if args.explain:
        print(explain(info))
    h, w = scene.grid_shape
    reach = float(np.asarray(scene.reachable).mean())
    print(f"wrote {args.out}: {h}x{w} cells of {float(scene.cell):g} m from {args.mesh} "
          f"({100 * reach:.1f}% of cells are start cells); load with "
          f"crjax.datasets.dataset.load_scene")
    return 0


def _demo_training(args, out: Path, data: Path) -> None:
    """The demo's short training run, its evaluation on the test split and figures."""
    from crjax.report import plots

    from . import demo
    from .evaluate.run import evaluate_run, format_table, val_probe
    from .train import train_and_evaluate
    from .train.config import demo_config
    from .train.loop import METRICS_FILE

    cfg = demo_config(args.train_steps)
    run = out / "train"
    summary = train_and_evaluate(cfg, data, run, force=args.force,
                                 progress=not args.no_progress,
                                 probe=val_probe(cfg, data, frames=32))
    p = plots.training_curves(run / METRICS_FILE, out / "training.png",
                              title=f"demo: remote classification, {cfg.steps} steps")
    print(f"wrote {p}")
    print(_train_summary(summary, run))
    res = evaluate_run(run, data, frames=args.eval_frames, headings=demo.HEADINGS,
                       progress=not args.no_progress)
    print(f"\ntest split ({args.eval_frames} frames; distance function in m):")
    print(format_table(res))
    print(demo.verdict(res))
    print(f"wrote {demo.prediction_figure(run, data, out / 'predictions.png', args.eval_frames)}")


def cmd_demo(args) -> int:
    from crjax.datasets.dataset import MANIFEST

    out = Path(args.out)
    data = out / "data"
    if out.exists() and not out.is_dir():
        raise CLIError(f"{out} exists and is not a directory")
    if out.is_dir() and any(out.iterdir()) and not (data / MANIFEST).is_file() and not args.force:
        raise CLIError(f"{out} is not empty and holds no crjax demo; choose another "
                       f"directory or pass --force")
    import time

    from . import demo

    t0 = time.perf_counter()
    tr, va, te = args.scenes
    _generate(data, {"train": tr, "val": va, "test": te}, args, force=args.force)
    print(f"dataset: {data}")
    for p in demo.overview_figures(data, out, args.frames):
        print(f"wrote {p}")
    if args.train_steps > 0:
        _demo_training(args, out, data)
    print(f"demo took {time.perf_counter() - t0:.0f} s")
    return 0


def cmd_bench(argv: Sequence[str]) -> int:
    import importlib

    try:
        bench = importlib.import_module("crjax.bench.suite")
    except ModuleNotFoundError as e:
        if e.name != "crjax.bench.suite":
            raise
        raise CLIError("crjax bench is not available in this installation "
                       "(no module crjax.bench.suite)") from None
    rc = bench.main(list(argv))
    return int(rc or 0)
