"""The budget study of `crjax paper`: the main method (classification, angle, noise) trained
at several step budgets, each with its own learning-rate schedule, to show where more
training stops paying and to choose the CPU-scale budgets from it.

Runs `budget_<N>` land in OUT/runs/ beside the suite's; the budget equal to the main
config's own steps is the suite's `cls` run itself (not trained twice). Each is
evaluated on the suite's test frames, and its learning curve (validation DF MAE from
`evaluate.run.val_probe` at every evaluation) is read from its metrics.jsonl. The
report gets `budget.png` (curves and final test MAE against the budget) and a table
with the gain of each budget over the previous one.
"""
from __future__ import annotations

import dataclasses
import json
from pathlib import Path

BUDGETS = {"cpu": (1500, 3000, 6000), "paper": (), "tiny": (2, 3)}
"""The default budgets per scale. At CPU scale a fourth, 12000 steps (`--budgets
1500,3000,6000,12000`), adds about 40 minutes to the suite, which the 4-hour aim of
`make paper` does not leave room for; docs/evaluation.md gives what it measured."""
LR_FACTOR = 5.0
"""The learning-rate experiment: a run's config with its initial and peak learning
rates this many times higher, at the same budget."""
LR_RUNS = {"cls": "cls_lr5"}
"""{suite run: its learning-rate experiment}: the main method."""
LR_CHOICE = {"supervised": (1.0, 5.0, 25.0)}
"""{suite run: the factors of its config's learning rates it is trained at}: its Table 1
row is the one of the lowest final validation DF MAE (the learning-curve probe, on val
frames: the test split plays no part in the choice), so an upper bound is not held back
by a learning rate set for another method. Run names: `choice_name`."""
FLAT_GAIN = 0.03
"""The curve is flat from a budget on when every further doubling gains less than this
share of MAE."""


def read_curve(workdir: Path) -> list[dict]:
    """The validation records with a decoded DF MAE of a run's metrics.jsonl."""
    f = Path(workdir) / "metrics.jsonl"
    if not f.is_file():
        return []
    recs = [json.loads(x) for x in f.read_text().splitlines() if x.strip()]
    return [r for r in recs if r.get("kind") == "val" and "df_mae" in r]


def budget_dirs(out: Path, main_steps: int, budgets) -> dict[int, Path]:
    """{budget: run directory}; the main config's own budget is runs/cls."""
    return {n: out / "runs" / ("cls" if n == main_steps else f"budget_{n}") for n in budgets}


def suite_probe(cfg, data_dir: Path, frames: int, grid: int):
    """The learning-curve probe of a suite run: `val_probe` on its default val frames and
    grid, or on the suite's own evaluation frames and grid where those are smaller (the
    tiny scale), so a smoke run probes no more than it evaluates and shares the
    evaluation's compiled functions."""
    from crjax.evaluate.run import PROBE_FRAMES, PROBE_GRID, val_probe

    return val_probe(cfg, data_dir, frames=min(frames, PROBE_FRAMES), grid=min(grid, PROBE_GRID))


def trained_result(wd: Path, cfg, data_dir: Path, frames: int, grid: int, progress: bool,
                   say, what: str, test_dir: Path | None = None) -> dict:
    """Train (or resume, with the learning-curve probe) the run `cfg` on `data_dir` in
    `wd` unless it is finished, then its result on the test split of `test_dir`
    (default `data_dir`): the kept evaluation if it was made under the current rules on
    these frames and grid, else a new one. `what` is said before training."""
    from crjax.evaluate.run import current_result, evaluate_run
    from crjax.train import train_and_evaluate

    if not (wd / "final.json").is_file():
        say(what)
        train_and_evaluate(cfg, data_dir, wd, progress=progress,
                           probe=suite_probe(cfg, data_dir, frames, grid))
    f = wd / "eval" / "test_metrics.json"
    old = json.loads(f.read_text()) if f.is_file() else None
    if old and current_result(old, frames, grid):
        return old
    return evaluate_run(wd, test_dir or data_dir, frames=frames, grid=grid,
                        progress=progress, calibration_data=test_dir)


def budget_runs(out: Path, cls_config, budgets) -> dict[int, tuple[Path, object]]:
    """{budget: (run directory, the main config at that budget)} of the budget study."""
    return {n: (wd, dataclasses.replace(cls_config, steps=int(n)))
            for n, wd in budget_dirs(out, cls_config.steps, budgets).items()}


def stage_budget(out: Path, cls_config, data_dir: Path, budgets, frames: int, grid: int,
                 progress: bool, say) -> dict:
    """Train (or resume) and evaluate every budget; returns {budget: test result}."""
    return {n: trained_result(wd, cfg, data_dir, frames, grid, progress, say,
                              f"budget study: train {n} steps ({wd.name})")
            for n, (wd, cfg) in budget_runs(out, cls_config, budgets).items()}


def lr_config(config, factor: float = LR_FACTOR):
    return dataclasses.replace(config, lr_init=config.lr_init * factor,
                               lr_peak=config.lr_peak * factor)


def lr_runs(out: Path, bases: dict) -> dict[str, tuple[Path, object, Path]]:
    """{suite run: (run directory, config, training data)} of the learning-rate
    experiment of each run in `bases` ({name of LR_RUNS: (its config, its training
    data)})."""
    return {name: (Path(out) / "runs" / LR_RUNS[name], lr_config(config), data_dir)
            for name, (config, data_dir) in bases.items()}


def stage_lr(out: Path, bases: dict, test_dir: Path, frames: int, grid: int,
             progress: bool, say) -> dict:
    """Train (or resume) and evaluate the learning-rate experiment of each suite run in
    `bases` (as `lr_runs` takes them) on the test split of `test_dir`; returns {name:
    test result}."""
    return {name: trained_result(wd, cfg, data_dir, frames, grid, progress, say,
                                 f"learning-rate experiment: train {wd.name} "
                                 f"(peak {cfg.lr_peak:g})", test_dir=test_dir)
            for name, (wd, cfg, data_dir) in lr_runs(out, bases).items()}


def choice_name(name: str, factor: float) -> str:
    """The run of suite run `name` at `factor` times its learning rates (`LR_CHOICE`):
    `name` itself at 1, else e.g. "supervised_lr5"."""
    return name if factor == 1 else f"{name}_lr{factor:g}"


def choice_runs(out: Path, name: str, config) -> dict[str, tuple[Path, object]]:
    """{run name: (run directory, config)} of the LR_CHOICE candidates of suite run
    `name` other than the run itself (factor 1), from its `config`."""
    return {choice_name(name, f): (Path(out) / "runs" / choice_name(name, f),
                                   lr_config(config, f)) for f in LR_CHOICE[name] if f != 1}


def _final_probe(wd: Path) -> float | None:
    curve = read_curve(wd)
    return curve[-1]["df_mae"] if curve else None


def choose_lr(out: Path, name: str, results: dict) -> dict:
    """The result of the candidate (of `results`: {run name: test result}) of suite run
    `name` with the lowest final validation DF MAE, with "lr_choice": {"chosen", "runs":
    {run: {"factor", "val_df_mae", "test_mae"}}}. A candidate without a probe is not
    chosen (it takes part only if none has one)."""
    factors = {choice_name(name, f): f for f in LR_CHOICE[name]}
    val = {r: _final_probe(Path(out) / "runs" / r) for r in results}
    ranked = sorted(results, key=lambda r: (val[r] is None, val[r] or 0.0, factors[r]))
    runs = {r: {"factor": factors[r], "val_df_mae": val[r],
                "test_mae": results[r]["metrics"]["mae"]} for r in ranked}
    return dict(results[ranked[0]], lr_choice={"chosen": ranked[0], "runs": runs})


def stage_choice(out: Path, res: dict, bases: dict, test_dir: Path, frames: int, grid: int,
                 progress: bool, say) -> dict:
    """`res` with the row of each suite run in `bases` ({name of LR_CHOICE: (its
    config, its training data)}, evaluated in `res`) replaced by its chosen candidate
    (`choose_lr`), the others trained (or resumed) and evaluated on `test_dir`."""
    res = dict(res)
    for name, (config, data_dir) in bases.items():
        if name not in res:
            continue
        cands = {name: res[name]}
        for run, (wd, cfg) in choice_runs(out, name, config).items():
            cands[run] = trained_result(wd, cfg, data_dir, frames, grid, progress, say,
                                        f"learning-rate choice: train {run} (peak "
                                        f"{cfg.lr_peak:g})", test_dir=test_dir)
        res[name] = choose_lr(out, name, cands)
    return res


def existing_choice(out: Path, res: dict) -> dict:
    """`res` (a partial run's results) with each LR_CHOICE row chosen among the
    candidates evaluated so far."""
    res = dict(res)
    for name, factors in LR_CHOICE.items():
        if name not in res:
            continue
        cands = {name: res[name]}
        for f in factors:
            g = Path(out) / "runs" / choice_name(name, f) / "eval" / "test_metrics.json"
            if f != 1 and g.is_file():
                cands[choice_name(name, f)] = json.loads(g.read_text())
        res[name] = choose_lr(out, name, cands)
    return res


def choice_lines(res: dict) -> list[str]:
    """One report line per LR_CHOICE row: the candidates' validation and test DF MAE
    and the one chosen."""
    lines = []
    for name in LR_CHOICE:
        c = (res.get(name) or {}).get("lr_choice")
        if not c:
            continue
        fmt = lambda v: "-" if v is None else f"{v:.3f}"  # noqa: E731
        each = "; ".join(f"{r} ({v['factor']:g}x): val {fmt(v['val_df_mae'])}, test "
                         f"{v['test_mae']:.3f}" for r, v in c["runs"].items())
        lines += [f"Learning rate of {name}, chosen on validation (final val DF MAE of the "
                  f"learning-curve probe) among {len(c['runs'])} runs: {each} m. Its "
                  f"Table 1 row is {c['chosen']}.", ""]
    return lines


def lr_result(out: Path) -> dict:
    """{suite run: the test result of its learning-rate experiment} of those evaluated."""
    files = {n: out / "runs" / r / "eval" / "test_metrics.json" for n, r in LR_RUNS.items()}
    return {n: json.loads(f.read_text()) for n, f in files.items() if f.is_file()}


def _final_val(wd: Path) -> tuple[str, float | None]:
    """("NLL" or "loss", its value) of a finished run's last validation."""
    f = wd / "final.json"
    val = json.loads(f.read_text()).get("val", {}) if f.is_file() else {}
    return ("NLL", val["nll"]) if "nll" in val else ("loss", val.get("loss"))


def lr_lines(out: Path, res: dict, fast: dict | None) -> list[str]:
    """The learning-rate experiments' statements: final validation NLL (loss where a
    run has no NLL), test DF MAE and floor IoU of each pair of runs, and the paired
    interval of their test DF MAE difference."""
    from crjax.evaluate.metrics import paired_bootstrap_mae

    fmt = lambda v: "-" if v is None else f"{v:.3f}"  # noqa: E731
    lines = []
    for name, run in LR_RUNS.items():
        base, lr = res.get(name), (fast or {}).get(name)
        if not base or not lr:
            continue
        (what, v_lr), (_, v_base) = _final_val(out / "runs" / run), _final_val(
            out / "runs" / name)
        pa, pb = lr["per_frame"], base["per_frame"]
        ci = paired_bootstrap_mae(pa["abs_err"], pa["count"], pb["abs_err"], pb["count"])
        a, b = lr["metrics"], base["metrics"]
        lines += [f"Learning rate: the {name} run with {LR_FACTOR:g}x its initial and peak "
                  f"learning rates ({run}), the same budget: final val {what} {fmt(v_lr)} against "
                  f"{fmt(v_base)}; test DF MAE {a['mae']:.3f} against {b['mae']:.3f} m "
                  f"(difference {ci['diff']:+.3f}, 95 % interval [{ci['lo']:+.3f}, "
                  f"{ci['hi']:+.3f}] over {ci['frames']} frames); floor IoU "
                  f"{fmt(a.get('iou'))} against {fmt(b.get('iou'))}.", ""]
    return lines


def collect(out: Path, main_steps: int, budgets) -> dict:
    """{budget: test result} of the budget runs evaluated so far (a partial report)."""
    res = {}
    for n, wd in budget_dirs(out, main_steps, budgets).items():
        f = wd / "eval" / "test_metrics.json"
        if f.is_file():
            res[n] = json.loads(f.read_text())
    return res


def summary(res: dict) -> list[dict]:
    """Rows per budget: steps, test MAE / IoU, the gain over the previous budget."""
    rows, prev = [], None
    for n in sorted(res):
        m = res[n]["metrics"]
        gain = None if prev is None else (prev - m["mae"]) / prev
        rows.append({"steps": int(n), "mae": m["mae"], "iou": m.get("iou"),
                     "gain_over_previous": gain})
        prev = m["mae"]
    return rows


def flattens_at(rows: list[dict]) -> int | None:
    """The smallest budget from which every further doubling gains less than FLAT_GAIN
    of MAE (a small gain followed by a larger one is not flat); None if the last
    doubling still gains FLAT_GAIN or more, or with fewer than two budgets."""
    flat = None
    for a, b in zip(rows, rows[1:], strict=False):  # consecutive pairs
        small = b["gain_over_previous"] is not None and b["gain_over_previous"] < FLAT_GAIN
        flat = (a["steps"] if flat is None else flat) if small else None
    return flat


def table(rows: list[dict], zero: float | None, chance: float | None) -> str:
    lines = ["| steps | test DF MAE (m) | gain over previous | floor IoU | MAE / all-zero | "
             "MAE / chance |", "|---|---|---|---|---|---|"]
    for r in rows:
        g = "-" if r["gain_over_previous"] is None else f"{100 * r['gain_over_previous']:+.1f} %"
        lines.append("| " + " | ".join([
            str(r["steps"]), f"{r['mae']:.3f}", g,
            "-" if r["iou"] is None else f"{r['iou']:.3f}",
            "-" if not zero else f"{r['mae'] / zero:.2f}",
            "-" if not chance else f"{r['mae'] / chance:.2f}"]) + " |")
    return "\n".join(lines)


def figure(out: Path, res: dict, main_steps: int, path: Path) -> str:
    """budget.png: validation DF MAE per step for every budget (left) and test DF MAE
    against the budget (right), with the all-zero and chance MAE."""
    from crjax.report.plots import new_figure, save_png

    fig = new_figure(11, 4.0)
    ax1, ax2 = fig.subplots(1, 2, gridspec_kw={"wspace": 0.3})
    dirs = budget_dirs(out, main_steps, res)
    for n in sorted(res):
        c = read_curve(dirs[n])
        if c:
            ax1.plot([r["step"] for r in c], [r["df_mae"] for r in c], "o-", ms=3,
                     label=f"{n} steps")
    ax1.set_xlabel("step")
    ax1.set_ylabel("val DF MAE (m)")
    ax1.set_title("learning curves (each budget its own schedule)")
    ax1.legend(fontsize=8)
    rows = summary(res)
    ax2.plot([r["steps"] for r in rows], [r["mae"] for r in rows], "o-", color="#08519c",
             label="classification (angle, noise)")
    any_r = next(iter(res.values()))
    for key, colour, label in (("zero", "#d62728", "predict 0"),
                               ("chance", "#ff7f0e", "chance (train mean)")):
        v = (any_r.get(key) or {}).get("mae")
        if v is not None:
            ax2.axhline(v, color=colour, ls="--", lw=1, label=label)
    ax2.set_xscale("log")
    ax2.set_xticks([r["steps"] for r in rows], [str(r["steps"]) for r in rows])
    ax2.set_xlabel("training steps (budget)")
    ax2.set_ylabel("test DF MAE (m)")
    ax2.set_title("test DF MAE against the budget")
    ax2.legend(fontsize=8)
    return save_png(fig, path, 100)
