"""The reproduction suite at a multiple of its budget (`crjax paper OUT --budget-scale K`):
every chosen run at K times its config's steps (the schedule stretched with them), in
OUT/x<K>/ beside the suite in OUT, on the same datasets (OUT/x<K>/data links to
OUT/data), with its own report in OUT/x<K>/report. That report adds the paper's trends
at both budgets side by side and `budget_frames.png`: test DF MAE and the AUROC of
"free" against training frames for every variant trained at more than one budget.

The main run at K times its steps is the budget study's `budget_<N>` run of OUT where
that one exists with the same config: it is linked, not trained twice.

    sub, scale = prepare(out, "cpu", 8)          # OUT/x8, "cpu-x8"
    lines = report_lines(out, sub, res, rep)      # into the scaled suite's report
"""
from __future__ import annotations

import json
import os
from pathlib import Path

from crjax.report import paper_budget
from crjax.report.paper_plan import RUNS, get_scale, load_config, scaled
from crjax.report.paper_stages import collect
from crjax.report.paper_tables import best_replay, paired
from crjax.train.config import TrainConfig

PAPER_FRAMES = 20 * 360 * 10 * 500
"""The paper's training frames: 20 epochs (its implementation details) of a dataset of
this suite's size (360 training scenes, 10 walks of 500 steps each)."""

CLAIMS = (  # (claim, a, b, op: "MAE of a op MAE of b"), the paper's Table 1 trends
    ("Classification beats Regression-L1 (angle)", "cls", "l1", "<"),
    ("Classification beats Regression-L1 (no angle)", "cls_noangle", "l1_noangle", "<"),
    ("Classification beats Regression-L1 (no noise)", "cls_nonoise", "l1_nonoise", "<"),
    ("Angle conditioning helps classification", "cls", "cls_noangle", "<"),
    ("Training without noise is at least as good", "cls_nonoise", "cls", "<="),
    ("Classification beats free space", "cls", "free_space", "<"),
    ("Classification beats the predicted depthmap", "cls", "depth_pred", "<"),
    ("Supervised is the upper bound", "supervised", None, "<="),  # None: the best replay run
)


def suite_dir(out: Path, factor: int) -> Path:
    return Path(out) / f"x{int(factor)}"


def _link(path: Path, target: Path) -> None:
    """A relative symbolic link at `path` to `target` (left as it is if another process
    made it first)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        os.symlink(os.path.relpath(target, path.parent), path)
    except FileExistsError:
        pass


def _reuse_main(out: Path, sub: Path, scale: str) -> None:
    """Link the scaled suite's main run to the budget study's run of the same config."""
    cfg = load_config(RUNS[0], scale)
    src, dst = Path(out) / "runs" / f"budget_{cfg.steps}", sub / "runs" / RUNS[0].name
    f = src / "config.json"
    if dst.exists() or dst.is_symlink() or not f.is_file():
        return
    if TrainConfig.current_form(json.loads(f.read_text()).get("config")) == json.loads(
            json.dumps(cfg.to_dict())):
        _link(dst, src)


def check_factor(factor) -> int:
    """`factor` if it is a positive integer, else ValueError naming it."""
    if isinstance(factor, bool) or not isinstance(factor, int) or factor < 1:
        raise ValueError(f"the budget scale must be a positive integer (got {factor!r})")
    return factor


def prepare(out: str | Path, scale: str, factor: int) -> tuple[Path, str]:
    """(directory, scale name) of the suite of `scale` at `factor` times its steps:
    `out` and `scale` themselves for 1, else OUT/x<factor> with its data linked to
    OUT/data (created) and the scale `paper_plan.scaled(scale, factor)`. ValueError for
    a factor that is not a positive integer or an OUT/x<K>/data of other datasets."""
    check_factor(factor)
    out = Path(out)
    if factor == 1:
        return out, scale
    name = scaled(scale, factor)
    get_scale(name)
    sub, data = suite_dir(out, factor), out / "data"
    data.mkdir(parents=True, exist_ok=True)
    link = sub / "data"
    if not (link.exists() or link.is_symlink()):
        _link(link, data)
    if link.resolve() != data.resolve():
        raise ValueError(f"{link} holds datasets of its own; a suite at {factor}x the "
                         f"budget uses those of {data} (move {link} away)")
    _reuse_main(out, sub, name)
    return sub, name


def _cell(v: dict | None) -> str:
    if v is None:
        return "not measured"
    words = "holds" if v["holds"] else "does NOT hold"
    if "diff" in v:
        words += (f" ({v['diff']:+.3f} [{v['lo']:+.3f}, {v['hi']:+.3f}]"
                  f"{', significant' if v['significant'] else ''})")
    return f"{v['a']:.3f} vs {v['b']:.3f}: {words}"


def trend_table(base: dict, res: dict, base_steps: int, steps: int) -> str:
    """Markdown: each claim of CLAIMS on the suite's results (`base`, at `base_steps`
    of the main run) and on the scaled suite's (`res`): both MAEs (m), the verdict and
    the paired 95 % interval of the difference."""
    lines = [f"| claim | {base_steps} steps | {steps} steps |", "|---|---|---|"]
    for claim, a, b, op in CLAIMS:
        cells = [_cell(paired(r, a, b or best_replay(r) or "-", op)) for r in (base, res)]
        lines.append(f"| {claim} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _frames(result: dict, batch_frames: int) -> int:
    return int(result["step"]) * int(batch_frames)


def curves(out: Path, sub: Path, scale: str) -> dict[str, list[tuple[int, dict]]]:
    """{run: [(training frames, test result)], by frames} of every Table 1 run evaluated
    in the suite (`out`), its budget study and the scaled suite (`sub`)."""
    batch = {r.name: load_config(r, scale).batch_frames for r in RUNS}
    pts: dict[str, dict[int, dict]] = {}
    for where in (out, sub):
        res = paper_budget.existing_choice(where, collect(where))
        for name, r in res.items():
            if name in batch and "step" in r:
                pts.setdefault(name, {})[_frames(r, batch[name])] = r
    for f in sorted(Path(out).glob("runs/budget_*/eval/test_metrics.json")):
        r = json.loads(f.read_text())
        pts.setdefault(RUNS[0].name, {})[_frames(r, batch[RUNS[0].name])] = r
    return {k: sorted(v.items()) for k, v in pts.items()}


def _auroc(result: dict, of: str = "the run") -> float | None:
    """The AUROC of "free" of the run's breakdown at the result's step (`of`: "the run",
    its expected steps, or "visible in the frame", visibility alone)."""
    f = Path(result.get("run", "")) / "eval" / "breakdown_test.json"
    if not f.is_file():
        return None
    b = json.loads(f.read_text())
    return b["free_auroc"][of] if b.get("step") == result.get("step") else None


def figure(pts: dict, depthmap: dict | None, path: Path) -> str:
    """budget_frames.png: test DF MAE (left) and the AUROC of "free" (right) against
    training frames (log axis) of every run with more than one budget, the simulated
    depthmap and predicting 0 as lines on the left, visibility alone's AUROC (what the
    goal compares with) on the right, the paper's training size marked."""
    from crjax.report.plots import new_figure, save_png

    fig = new_figure(11, 4.2)
    ax1, ax2 = fig.subplots(1, 2, gridspec_kw={"wspace": 0.3})
    many = {k: v for k, v in pts.items() if len(v) > 1}
    for name, p in sorted(many.items()):
        ax1.plot([f for f, _ in p], [r["metrics"]["mae"] for _, r in p], "o-", ms=3, label=name)
        a = [(f, _auroc(r)) for f, r in p]
        a = [(f, v) for f, v in a if v is not None]
        if a:
            ax2.plot([f for f, _ in a], [v for _, v in a], "o-", ms=3, label=name)
    any_r = next((r for p in many.values() for _, r in p), None) or {}
    for v, colour, label in (((any_r.get("zero") or {}).get("mae"), "#d62728", "predict 0"),
                             ((depthmap or {}).get("metrics", {}).get("mae"), "#2ca02c",
                              "simulated depthmap")):
        if v is not None:
            ax1.axhline(v, color=colour, ls="--", lw=1, label=label)
    seen = next((v for p in many.values() for _, r in p
                 if (v := _auroc(r, "visible in the frame")) is not None), None)
    if seen is not None:  # the same test points for every run
        ax2.axhline(seen, color="#9467bd", ls="--", lw=1, label="visible in the frame")
    for ax in (ax1, ax2):
        ax.axvline(PAPER_FRAMES, color="grey", ls=":", lw=1, label="the paper's training")
        ax.set_xscale("log")
        ax.set_xlabel("training frames")
        ax.legend(fontsize=7)
    ax1.set_ylabel("test DF MAE (m)")
    ax2.set_ylabel('AUROC of "free" (expected steps)')
    ax1.set_title("DF error against the training budget")
    ax2.set_title("free against occupied points")
    return save_png(fig, path, 100)


def report_lines(out: Path, sub: Path, scale: str, res: dict, rep: Path) -> list[str]:
    """The scaled suite's report section: the trends at both budgets and the figure."""
    base = paper_budget.existing_choice(out, collect(out))
    f = get_scale(scale).steps_factor
    steps = load_config(RUNS[0], scale).steps
    lines = [f"## The trends at {f}x the budget", "",
             f"Each claim on the suite in {out} (main run {steps // f} steps) and on this "
             f"one ({steps} steps): both test DF MAEs (m), the verdict, and the paired "
             "difference with its 95 % bootstrap interval over the shared test frames.", "",
             trend_table(base, res, steps // f, steps), ""]
    pts = curves(out, sub, scale)
    if any(len(p) > 1 for p in pts.values()):
        figure(pts, res.get("depthmap") or base.get("depthmap"), rep / "budget_frames.png")
        lines += ["![DF MAE against training frames](budget_frames.png)", "",
                  f"The paper's training: about {PAPER_FRAMES / 1e6:.0f} million frames "
                  "(20 epochs of a dataset of this size).", ""]
    return lines
