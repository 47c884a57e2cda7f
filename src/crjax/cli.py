"""Command line: `crjax ...` or `python -m crjax ...`.

    crjax data OUT [--homes gibson|compact --train 360 --val 35 --test 35 --grid 288
                    --cell 0.05 --walks 10
                    --steps 500 --noise ans|pyrobot|none --turn-deg 10 | --egocentric
                    --images --seed 0 --force --no-progress]
    crjax stats DATA [--out DIR] [--split test] [--frames 256] [--grid 64] [--force]
    crjax scene export --seed S [--split train] [--homes gibson] [--grid 288] [--force] OUT.glb
    crjax scene import MESH OUT.npz [--cell 0.05] [--up-axis z] [--grid H[xW]] [--force]
    crjax train --config CFG.json [--data DATA] [--workdir DIR] [--steps N] [--force]
                [--stop-after STEP]
    (data, train and paper also take --coordinator HOST:PORT --num-processes N
     --process-id I: one process of a multi-process run, `crjax.cluster`)
    crjax eval --workdir DIR [--data DATA] [--split test] [--frames 256] [--grid 64]
               [--headings 32] [--seed 0] [--recalibrate]
    crjax paper [OUT] [--scale cpu|paper|tiny]
    crjax demo OUT_DIR [--force]
    crjax bench ...        (crjax.bench.suite.main(argv), when that module is installed)

Invalid values (configuration, scene or dataset errors) print one `error: ...` line to
stderr and exit with status 2, without a traceback.

The parser of each subcommand is built by a function of its own (`build_parser`); the
commands themselves are in `crjax.cli_commands`.
"""
from __future__ import annotations

import argparse
import sys
from typing import Sequence

from .cli_commands import (  # noqa: F401
    CLIError,
    cmd_bench,
    cmd_breakdown,
    cmd_data,
    cmd_demo,
    cmd_eval,
    cmd_paper,
    cmd_scene_export,
    cmd_scene_import,
    cmd_stats,
    cmd_train,
    expected_errors,
)

EXIT_USAGE = 2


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


def _add_cluster_args(p: argparse.ArgumentParser) -> None:
    """The flags that make this process one of a multi-process run (`crjax.cluster`; the
    CRJAX_* or SLURM / Open MPI environment gives them too)."""
    from .cluster import HEARTBEAT_S

    g = p.add_argument_group("more than one process (docs/cluster.md)")
    g.add_argument("--coordinator", default=None, metavar="HOST:PORT",
                   help="address of process 0's coordinator (env CRJAX_COORDINATOR)")
    g.add_argument("--num-processes", type=int, default=None, metavar="N",
                   help="processes in the run (env CRJAX_NUM_PROCESSES; under srun or "
                        "mpirun all three come from the launcher)")
    g.add_argument("--process-id", type=int, default=None, metavar="I",
                   help="this process's id, 0..N-1 (env CRJAX_PROCESS_ID)")
    g.add_argument("--heartbeat-timeout", type=int, default=HEARTBEAT_S, metavar="S",
                   help=f"seconds without news from a process before the others count it "
                        f"as lost and stop (default {HEARTBEAT_S}; a killed process is "
                        f"noticed at once)")


def _add_run_args(p: argparse.ArgumentParser, split_help: str) -> None:
    """--workdir (a trained run), --data and --split, as `eval` and `breakdown` take them."""
    p.add_argument("--workdir", required=True, help="run directory of `crjax train`")
    p.add_argument("--data", default="data", help="dataset directory (default data)")
    p.add_argument("--split", default="test", help=split_help)


def _breakdown_parser(sub) -> None:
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


def _data_parser(sub) -> None:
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
    _add_cluster_args(p)
    p.set_defaults(func=cmd_data)


def _stats_parser(sub) -> None:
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


def _scene_export_parser(ssub) -> None:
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


def _scene_import_parser(ssub) -> None:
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


def _scene_parser(sub) -> None:
    p = sub.add_parser("scene", help="export or import scenes")
    ssub = p.add_subparsers(dest="scene_command", metavar="ACTION", required=True)
    _scene_export_parser(ssub)
    _scene_import_parser(ssub)


def _train_parser(sub) -> None:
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
    p.add_argument("--stop-after", type=int, default=None, metavar="STEP",
                   help="stop once STEP steps are done, checkpointed, without the final "
                        "evaluation (for time-limited jobs: the same command without it "
                        "resumes and finishes)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    _add_cluster_args(p)
    p.set_defaults(func=cmd_train)


def _eval_parser(sub) -> None:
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


def _paper_parser(sub) -> None:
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
    p.add_argument("--budget-scale", type=int, default=1, metavar="K",
                   help="every run at K times its steps, in OUT/xK on OUT's datasets, "
                        "with the trends beside those of the suite in OUT (default 1: "
                        "the suite itself; no budget study unless --budgets is given)")
    p.add_argument("--runs", default=None, metavar="NAME,NAME,...",
                   help="train and evaluate only these runs (must include cls; default "
                        "all: cls, l1, cls_noangle, cls_nonoise, free_space, supervised, "
                        "ego_cls, ego_l1, ego_echo_cls, ego_fused_cls, ego_echo_l1, "
                        "ego_fused_l1, l1_noangle, l1_nonoise, l2, l2_noangle, "
                        "depth_pred); the report lists the others as missing")
    p.add_argument("--report-only", action="store_true",
                   help="rebuild OUT/report from the results that exist (a partial run)")
    p.add_argument("--train-only", action="store_true",
                   help="make the datasets and train every run, evaluate nothing (a "
                        "multi-process run does this, then process 0 evaluates alone)")
    p.add_argument("--other-test", default=None, metavar="DATA",
                   help="also score every Table 1 run on DATA's test split (e.g. a dataset "
                        "of your own scenes, `crjax data --scenes`), with the decoding "
                        "choices of its own training data: two more Table 1 columns")
    p.add_argument("--no-figures", action="store_true",
                   help="no topography and figures (the tables and the report only)")
    p.add_argument("--no-progress", action="store_true")
    _add_cluster_args(p)
    p.set_defaults(func=cmd_paper)


def _demo_parser(sub) -> None:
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


def build_parser() -> argparse.ArgumentParser:
    """The `crjax` argument parser: one subparser per command (`cmd_*` in `func`)."""
    from . import __version__

    ap = argparse.ArgumentParser(
        prog="crjax", description="Collision Replay in JAX: random-walk datasets, scenes, "
                                  "figures.")
    ap.add_argument("--version", action="version", version=f"crjax {__version__}")
    sub = ap.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for add in (_data_parser, _stats_parser, _scene_parser, _train_parser, _eval_parser,
                _breakdown_parser, _paper_parser, _demo_parser):
        add(sub)
    # `crjax bench ARGS...` is dispatched in main() before parsing, so that every
    # argument (options included) reaches crjax.bench.suite.main unchanged
    sub.add_parser("bench", help="benchmarks: runs crjax.bench.suite.main(ARGS)", add_help=False)
    return ap


# ------------------------------------------------------------------ entry point
def use_all_cores(settings=None) -> None:
    """Split the CPU into one XLA host device per core (before JAX starts), so rollouts
    shard their batch axis over every core, and set crjax's CPU flags
    (`crjax.hostflags`); in a multi-process run (`settings`) the cores are shared among
    the processes on this machine, each bound to its own share of them
    (`cluster.pin_cores`). Leaves explicit XLA_FLAGS settings alone."""
    from .cluster import host_devices, pin_cores
    from .hostflags import set_xla_flags

    if "jax" not in sys.modules:  # JAX's threads take the cores they are started on
        pin_cores(settings)
    set_xla_flags(host_devices=host_devices(settings))


def _cluster_settings(args):
    """The multi-process settings of a command that takes them, else None."""
    from . import cluster

    if not hasattr(args, "num_processes"):
        return None
    return cluster.settings(args.coordinator, args.num_processes, args.process_id)


def _alone_argv(argv: list[str]) -> list[str]:
    """`argv` as one process: without its multi-process flags (abbreviated ones too),
    and with `--num-processes 1`, which overrides the environment's settings (CRJAX_*,
    SLURM, Open MPI)."""
    p = argparse.ArgumentParser(add_help=False)
    _add_cluster_args(p)
    return p.parse_known_args(argv)[1] + ["--num-processes", "1", "--process-id", "0"]


def _run(argv: list[str]) -> int:
    from . import cluster

    if argv and argv[0] == "bench":
        use_all_cores()
        return cmd_bench(argv[1:])
    args = build_parser().parse_args(argv)
    settings = _cluster_settings(args)
    if settings is not None:  # what process 0 runs alone once the run is over (paper)
        args.alone_argv = _alone_argv(argv)
    use_all_cores(settings)
    cluster.join(settings, heartbeat_s=getattr(args, "heartbeat_timeout", cluster.HEARTBEAT_S))
    return int(args.func(args) or 0)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status (0 ok, 2 invalid input). A process
    of a multi-process run that fails exits at once (`crjax.cluster.leave`)."""
    from . import cluster

    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        status = _run(argv)
    except (cluster.ClusterError, *expected_errors()) as e:
        msg = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        print(f"error: {msg}", file=sys.stderr)
        status = EXIT_USAGE
    if status != 0 and cluster.joined() is not None:
        cluster.leave(status)
    return status


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
