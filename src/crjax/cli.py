"""Command line: `crjax ...` or `python -m crjax ...`.

    crjax data OUT [--homes gibson|compact --train 360 --val 35 --test 35 --grid 288
                    --cell 0.05 --walks 10
                    --steps 500 --noise ans|pyrobot|none --turn-deg 10 | --egocentric
                    --images --seed 0 --force --no-progress]
    crjax stats DATA [--out DIR] [--split test] [--frames 256] [--grid 64] [--force]
    crjax scene export --seed S [--split train] [--homes gibson] [--grid 288] [--force] OUT.glb
    crjax scene import MESH OUT.npz [--cell 0.05] [--up-axis z] [--grid H[xW]] [--force]
    crjax train --config CFG.json [--data DATA] [--workdir DIR] [--steps N] [--force]
    crjax eval --workdir DIR [--data DATA] [--split test] [--frames 256] [--grid 64]
               [--headings 32] [--seed 0] [--recalibrate]
    crjax paper [OUT] [--scale cpu|paper|tiny]
    crjax demo OUT_DIR [--force]
    crjax bench ...        (crjax.bench.suite.main(argv), when that module is installed)

Invalid values (configuration, scene or dataset errors) print one `error: ...` line to
stderr and exit with status 2, without a traceback.
"""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Sequence

EXIT_USAGE = 2


class CLIError(Exception):
    """A user-facing error of the command line (printed as `error: ...`, exit 2)."""


def _expected_errors() -> tuple[type[BaseException], ...]:
    from .config import ConfigError
    from crjax.datasets.dataset import DatasetError
    from .evaluate.runs import EvalError
    from .scene.core import SceneError
    from .train.loop import TrainError

    return (ConfigError, SceneError, DatasetError, TrainError, EvalError, CLIError)


# ------------------------------------------------------------------ argument types
def _grid(text: str) -> tuple[int, int]:
    parts = text.lower().replace(",", "x").split("x")
    try:
        vals = [int(p) for p in parts]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected N or HxW cells, got {text!r}") from None
    if len(vals) == 1:
        vals = vals * 2
    if len(vals) != 2:
        raise argparse.ArgumentTypeError(f"expected N or HxW cells, got {text!r}")
    return vals[0], vals[1]


def _counts(text: str) -> tuple[int, int, int]:
    try:
        vals = tuple(int(p) for p in text.split(","))
    except ValueError:
        vals = ()
    if len(vals) != 3:
        raise argparse.ArgumentTypeError(f"expected TRAIN,VAL,TEST scene counts, got {text!r}")
    return vals  # type: ignore[return-value]


# ------------------------------------------------------------------ parser
HOMES_HELP = ("procedural home preset: gibson (large open homes whose statistics match the "
              "paper's Gibson scenes; the default) or compact (the original small-room homes)")


def _add_walk_args(p: argparse.ArgumentParser, *, hidden: bool = False) -> None:
    h = (lambda s: argparse.SUPPRESS) if hidden else (lambda s: s)
    p.add_argument("--homes", default=None, metavar="NAME", help=HOMES_HELP)
    p.add_argument("--walks", type=int, default=10, help=h("walks per scene (default 10)"))
    p.add_argument("--steps", type=int, default=500, help=h("steps per walk (default 500)"))
    p.add_argument("--grid", type=_grid, default=None, metavar="N|HxW",
                   help=h("scene grid in cells (default: the home preset's, 288 for gibson, "
                          "256 for compact)"))
    p.add_argument("--cell", type=float, default=0.05, help=h("cell size in m (default 0.05)"))
    p.add_argument("--seed", type=int, default=0, help=h("base seed of the walks (default 0)"))
    p.add_argument("--scenes-per-chunk", type=int, default=8,
                   help=h("scenes per .npz chunk (default 8)"))
    p.add_argument("--no-progress", action="store_true", help=h("no progress bar"))


def _add_run_args(p: argparse.ArgumentParser, split_help: str) -> None:
    """--workdir (a trained run), --data and --split, as `eval` and `breakdown` take them."""
    p.add_argument("--workdir", required=True, help="run directory of `crjax train`")
    p.add_argument("--data", default="data", help="dataset directory (default data)")
    p.add_argument("--split", default="test", help=split_help)


def _add_breakdown(sub) -> None:
    p = sub.add_parser("breakdown", help="where a remote run's DF error comes from",
                       description="Split the DF MAE of the remote run in WORKDIR into the "
                                   "parts of occupied, visible free and occluded free "
                                   "points, beside predicting 0 and the run's DF with the "
                                   "occupancy known (crjax.evaluate.breakdown); prints a "
                                   "Markdown table, writes WORKDIR/eval/breakdown_<split>.json.")
    _add_run_args(p, "split to break down (default test)")
    p.add_argument("--frames", type=int, default=48, help="frames per split (default 48)")
    p.add_argument("--grid", type=int, default=32, help="grid n x n (default 32)")
    p.add_argument("--headings", type=int, default=8, help="headings per point (default 8)")
    p.add_argument("--seed", type=int, default=0, help="frame selection seed (default 0)")
    p.set_defaults(func=cmd_breakdown)


def build_parser() -> argparse.ArgumentParser:
    from . import __version__

    ap = argparse.ArgumentParser(
        prog="crjax", description="Collision Replay in JAX: random-walk datasets, scenes, "
                                  "figures.")
    ap.add_argument("--version", action="version", version=f"crjax {__version__}")
    sub = ap.add_subparsers(dest="command", metavar="COMMAND", required=True)

    p = sub.add_parser("data", help="generate a random-walk dataset",
                       description="Generate (or resume) a random-walk dataset in OUT, of "
                                   "procedural homes and/or scenes of your own (--scenes); "
                                   "see OUT/FORMAT.md for the layout.")
    p.add_argument("out", metavar="OUT", help="dataset directory")
    p.add_argument("--train", type=int, default=None,
                   help="procedural train scenes (default 360, or 0 with --scenes)")
    p.add_argument("--val", type=int, default=None,
                   help="procedural val scenes (default 35, or 0 with --scenes)")
    p.add_argument("--test", type=int, default=None,
                   help="procedural test scenes (default 35, or 0 with --scenes)")
    p.add_argument("--scenes", default=None, metavar="SOURCE",
                   help="scenes of your own: a folder of meshes (OBJ, GLB, GLTF, PLY, STL) "
                        "and crjax scene .npz files, or a JSON / CSV list file naming each "
                        "with its split and import settings (crjax.scene.sources); they "
                        "join the procedural scenes of their split")
    p.add_argument("--val-frac", type=float, default=0.1,
                   help="share of --scenes without a split that go to val, by the hash of "
                        "their name (default 0.1)")
    p.add_argument("--test-frac", type=float, default=0.1,
                   help="the same for test (default 0.1)")
    _add_walk_args(p)
    p.add_argument("--noise", default="ans", help="actuation noise: ans, pyrobot or none "
                                                  "(default ans)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--turn-deg", type=float, default=None,
                   help="left/right turn in degrees (default 10)")
    g.add_argument("--egocentric", action="store_true",
                   help="the egocentric variant: 45 degree turns")
    p.add_argument("--images", action="store_true",
                   help="also store RGB-D frames for every step (large; they can be "
                        "re-rendered exactly from scene + pose instead)")
    p.add_argument("--force", action="store_true",
                   help="replace a different dataset in OUT / write into a non-empty directory")
    p.set_defaults(func=cmd_data)

    p = sub.add_parser("stats", help="evaluation-square statistics of a dataset's frames",
                       description="Per split: free share, DF = 0 share, mean DF, chance and "
                                   "all-zero MAE, occluded-and-free share, visible share of "
                                   "the free points, over the frames `crjax eval` scores, "
                                   "beside the paper's Gibson figures; writes stats.json, "
                                   "stats.md and the DF histogram df_hist.png.")
    p.add_argument("data", metavar="DATA", help="dataset directory")
    p.add_argument("--out", default=None,
                   help="directory for stats.json/.md/df_hist.png (default out/stats/NAME)")
    p.add_argument("--split", action="append", default=None,
                   help="a split to describe (repeatable; default every split)")
    p.add_argument("--frames", type=int, default=256, help="frames per split (default 256)")
    p.add_argument("--grid", type=int, default=64, help="evaluation grid n x n (default 64)")
    p.add_argument("--seed", type=int, default=0, help="frame selection seed (default 0)")
    p.add_argument("--force", action="store_true", help="overwrite earlier statistics in OUT")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=cmd_stats)

    p = sub.add_parser("scene", help="export or import scenes")
    ssub = p.add_subparsers(dest="scene_command", metavar="ACTION", required=True)
    q = ssub.add_parser("export", help="procedural scene -> GLB mesh")
    q.add_argument("out", metavar="OUT.glb")
    q.add_argument("--seed", type=int, required=True,
                   help="scene index S within --split (its procedural seed is "
                        "split_seeds(split, 1, start=S)[0]; for train that is S)")
    q.add_argument("--split", default="train", help="train, val or test (default train)")
    q.add_argument("--homes", default="gibson", metavar="NAME", help=HOMES_HELP)
    q.add_argument("--grid", type=_grid, default=None, metavar="N|HxW",
                   help="scene grid in cells (default: the preset's)")
    q.add_argument("--cell", type=float, default=0.05)
    q.add_argument("--force", action="store_true", help="overwrite OUT.glb")
    q.set_defaults(func=cmd_scene_export)
    q = ssub.add_parser("import", help="mesh (OBJ/GLB/GLTF/PLY/STL) -> heightfield .npz")
    q.add_argument("mesh", metavar="MESH")
    q.add_argument("out", metavar="OUT.npz")
    q.add_argument("--cell", type=float, default=0.05, help="cell size in m (default 0.05)")
    q.add_argument("--up-axis", default="z", help="the mesh's up axis: x, y, z, -x, -y, -z "
                                                  "(default z; 'y' for most GLB/OBJ)")
    q.add_argument("--grid", type=_grid, default=None, metavar="N|HxW",
                   help="fixed grid (default: the mesh's footprint)")
    q.add_argument("--level", type=int, default=0,
                   help="which storey's floor, 0 the lowest (default 0)")
    q.add_argument("--subcells", type=int, default=2,
                   help="judge each cell from N x N subcells (1 or even; default 2)")
    q.add_argument("--explain", action="store_true",
                   help="print what the import decided (floor, storeys, winding, ceiling)")
    q.add_argument("--force", action="store_true", help="overwrite OUT.npz")
    q.set_defaults(func=cmd_scene_import)

    p = sub.add_parser("train", help="train a model on a dataset (resumes after a kill)",
                       description="Train the model of a TrainConfig JSON file on DATA, "
                                   "checkpointing into WORKDIR; re-running the same command "
                                   "resumes from the latest checkpoint.")
    p.add_argument("--config", required=True, help="TrainConfig JSON (experiments/configs/)")
    p.add_argument("--data", default="data", help="dataset directory (default data)")
    p.add_argument("--workdir", default=None,
                   help="run directory (default out/train/<config name>)")
    p.add_argument("--steps", type=int, default=None, help="override config steps")
    p.add_argument("--force", action="store_true",
                   help="replace a different run in WORKDIR")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_train)

    p = sub.add_parser("eval", help="evaluate a trained run (DF and floorplan metrics)",
                       description="Evaluate the latest checkpoint of the run in WORKDIR on "
                                   "a split of DATA (epsilon / thresholds chosen on val and "
                                   "stored in WORKDIR/eval/calibration.json); prints a "
                                   "Markdown table and writes WORKDIR/eval/<split>_metrics.json.")
    _add_run_args(p, "split to evaluate (default test)")
    p.add_argument("--frames", type=int, default=256, help="test frames (default 256)")
    p.add_argument("--grid", type=int, default=None,
                   help="evaluation grid n x n (default 64; a supervised run: its own)")
    p.add_argument("--headings", type=int, default=32,
                   help="headings decoded per point (default 32)")
    p.add_argument("--seed", type=int, default=0, help="frame selection seed (default 0)")
    p.add_argument("--recalibrate", action="store_true",
                   help="choose epsilon / thresholds on val again")
    p.add_argument("--calibration-data", default=None, metavar="OWN",
                   help="with DATA another dataset (cross-domain): the run's own training "
                        "dataset, whose val and train splits make the decoding choices "
                        "(default: where the run was trained from; DATA itself: DATA's own "
                        "splits, results in <split>_metrics.json); results in "
                        "WORKDIR/eval/<split>_metrics@<DATA's name>_choices@<OWN's name>.json")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_eval)

    _add_breakdown(sub)

    p = sub.add_parser("paper", help="the whole reduced-scale reproduction (resumable)",
                       description="Datasets, every Table 1 variant, the egocentric models, "
                                   "evaluation, tables, topography and figures into OUT "
                                   "(report in OUT/report); re-run to resume.")
    p.add_argument("out", metavar="OUT", nargs="?", default="out/paper")
    p.add_argument("--scale", default="cpu", choices=("cpu", "paper", "tiny"),
                   help="cpu (at most 4 h on 2 cores), paper (the paper's sizes, GPU), tiny "
                        "(smoke test)")
    p.add_argument("--homes", default="gibson", metavar="NAME", help=HOMES_HELP)
    p.add_argument("--frames", type=int, default=256, help="test frames per method")
    p.add_argument("--grid", type=int, default=None,
                   help="evaluation grid n x n (default the scale's: 64, tiny 16)")
    p.add_argument("--budgets", default=None, metavar="N,N,...",
                   help="step budgets of the budget study (default the scale's: cpu "
                        "1500,3000,6000; 'none' skips it)")
    p.add_argument("--runs", default=None, metavar="NAME,NAME,...",
                   help="train and evaluate only these runs (must include cls; default "
                        "all: cls, l1, cls_noangle, cls_nonoise, free_space, supervised, "
                        "ego_cls, ego_l1, l1_noangle, l1_nonoise, l2, l2_noangle, "
                        "depth_pred); the report lists the others as missing")
    p.add_argument("--report-only", action="store_true",
                   help="rebuild OUT/report from the results that exist (a partial run)")
    p.add_argument("--other-test", default=None, metavar="DATA",
                   help="also score every Table 1 run on DATA's test split (e.g. a dataset "
                        "of your own scenes, `crjax data --scenes`), with the decoding "
                        "choices of its own training data: two more Table 1 columns")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=cmd_paper)

    p = sub.add_parser("demo", help="a small dataset plus figures",
                       description="Generate a small dataset in OUT_DIR/data and write "
                                   "figures (PNG) into OUT_DIR.")
    p.add_argument("out", metavar="OUT_DIR")
    p.add_argument("--force", action="store_true")
    p.add_argument("--scenes", type=_counts, default=(200, 20, 35), help=argparse.SUPPRESS)
    p.add_argument("--frames", type=int, default=32, help=argparse.SUPPRESS)
    p.add_argument("--train-steps", type=int, default=900,
                   help="steps of the short training run (0: no training; default 900)")
    p.add_argument("--eval-frames", type=int, default=128,
                   help="test frames the demo's model is evaluated on (default 128)")
    _add_walk_args(p, hidden=True)
    p.set_defaults(func=cmd_demo)

    # `crjax bench ARGS...` is dispatched in main() before parsing, so that every
    # argument (options included) reaches crjax.bench.suite.main unchanged
    sub.add_parser("bench", help="benchmarks: runs crjax.bench.suite.main(ARGS)", add_help=False)
    return ap


# ------------------------------------------------------------------ commands
def _walk_config(args):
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
                    config=_walk_config(args), seed=args.seed, images=images, force=force,
                    progress=not args.no_progress, scenes_per_chunk=args.scenes_per_chunk,
                    **({"homes": args.homes} if getattr(args, "homes", None) else {}), **own)


def _data_splits(args) -> dict[str, int]:
    """The procedural scene counts of `crjax data`: as given, else the paper's 360/35/35
    (none with --scenes)."""
    from crjax.datasets.dataset import DEFAULT_SPLITS

    given = {k: getattr(args, k) for k in ("train", "val", "test")}
    if all(v is None for v in given.values()):
        return {} if args.scenes else dict(DEFAULT_SPLITS)
    return {k: 0 if v is None and args.scenes else DEFAULT_SPLITS[k] if v is None else v
            for k, v in given.items()}


def cmd_data(args) -> int:
    import time

    t0 = time.perf_counter()
    splits = _data_splits(args)
    if args.images and args.walks > 0 and args.steps > 0:
        from .config import CameraConfig

        cam = CameraConfig()
        frames = max(sum(splits.values()), 0) * args.walks * args.steps
        gb = frames * cam.width * cam.height * 5 / 1e9
        what = (f"{frames:,} RGB-D frames (~{gb:.1f} GB before compression)" if not args.scenes
                else f"{args.walks * args.steps:,} RGB-D frames per scene (~"
                     f"{args.walks * args.steps * cam.width * cam.height * 5 / 1e9:.2f} GB)")
        print(f"note: --images stores {what}; they can instead be re-rendered exactly from "
              f"scene + pose (crjax.datasets.dataset.render_walks)", file=sys.stderr)
    try:
        own = {} if args.scenes is None else dict(
            scenes=args.scenes, val_frac=args.val_frac, test_frac=args.test_frac)
        out = _generate(args.out, splits, args, force=args.force, images=args.images, **own)
    except KeyboardInterrupt:
        print(f"interrupted; run the same command again to resume ({args.out})",
              file=sys.stderr)
        return 130
    from crjax.datasets.dataset import load_manifest, split_counts

    m = load_manifest(out)
    n = sum(s["num_scenes"] for s in m["splits"].values())
    size = sum(f["bytes"] for f in m["files"].values())
    counts = split_counts(m)
    print(f"wrote {out}: {n} scenes ({counts}) on a {m['grid'][0]}x{m['grid'][1]} grid, "
          f"{m['walks_per_scene']} walks x {m['steps']} steps each, "
          f"{size / 1e6:.1f} MB in {time.perf_counter() - t0:.1f} s")
    empty = [k for k, v in m["splits"].items() if v["num_scenes"] == 0]
    if empty:
        print(f"note: no scenes in {', '.join(empty)}; `crjax train` needs train and val "
              f"scenes, `crjax eval` those of the split it scores", file=sys.stderr)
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
        summary = train_and_evaluate(cfg, args.data, workdir, force=args.force,
                                     progress=not args.no_progress,
                                     probe=val_probe(cfg, args.data))
    except KeyboardInterrupt:
        print(f"interrupted; run the same command again to resume from the latest "
              f"checkpoint in {workdir}", file=sys.stderr)
        return 130
    from crjax.report import plots
    from .train.loop import METRICS_FILE

    png = plots.training_curves(Path(workdir) / METRICS_FILE, Path(workdir) / "training.png",
                                title=f"{Path(args.config).stem}")
    print(_train_summary(summary, workdir))
    print(f"wrote {png}")
    return 0


def cmd_eval(args) -> int:
    from .evaluate.run import evaluate_run
    from .evaluate.tables import format_table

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
    from .evaluate.runs import EVAL_DIR

    if args.split not in ("train", "val", "test"):
        raise CLIError(f"unknown split {args.split!r}; expected train, val or test")
    res = error_breakdown(args.workdir, args.data, split=args.split, frames=args.frames,
                          grid=args.grid, headings=args.headings, seed=args.seed)
    out = Path(args.workdir) / EVAL_DIR / f"breakdown_{args.split}.json"
    atomic_write_bytes(out, (json.dumps(res, indent=1) + "\n").encode())
    print(format_breakdown(res))
    print(f"written: {out}")
    return 0


def cmd_paper(args) -> int:
    from crjax.report.paper import run_paper

    budgets = None
    if args.budgets is not None:
        try:
            budgets = () if args.budgets == "none" else tuple(
                int(v) for v in args.budgets.split(","))
        except ValueError:
            raise CLIError(f"--budgets must be N,N,... or 'none' (got {args.budgets!r})") from None
        if any(b < 1 for b in budgets):
            raise CLIError(f"--budgets must be positive step counts (got {args.budgets!r})")
    try:
        rep = run_paper(args.out, scale=args.scale, frames=args.frames, grid=args.grid,
                        homes=args.homes, progress=not args.no_progress,
                        report_only=args.report_only, budgets=budgets,
                        runs=None if args.runs is None else tuple(args.runs.split(",")),
                        other_test=args.other_test)
    except ValueError as e:
        if isinstance(e, _expected_errors()):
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
        from crjax.report import plots
        from .evaluate.run import evaluate_run, val_probe
        from .evaluate.tables import format_table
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


# ------------------------------------------------------------------ entry point
def use_all_cores() -> None:
    """Split the CPU into one XLA host device per core (before JAX starts), so rollouts
    shard their batch axis over every core, and set crjax's CPU flags
    (`crjax.hostflags`). Leaves explicit XLA_FLAGS settings alone."""
    from .hostflags import set_xla_flags

    set_xla_flags(host_devices=os.cpu_count() or 1)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status (0 ok, 2 invalid input)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    use_all_cores()
    expected = _expected_errors()
    try:
        if argv and argv[0] == "bench":
            return cmd_bench(argv[1:])
        args = build_parser().parse_args(argv)
        return int(args.func(args) or 0)
    except expected as e:
        msg = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        print(f"error: {msg}", file=sys.stderr)
        return EXIT_USAGE


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
