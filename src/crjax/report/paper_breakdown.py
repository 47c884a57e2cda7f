"""The paper suite's error breakdown (`crjax paper`, stage 4): where the DF error of the
main runs comes from (`crjax.evaluate.breakdown`), kept beside their evaluations and
written into the report, with one "why" statement under the main method's goals.

The targeted experiment behind that statement, run `cls_occupied`: the main config with
`occupied_points` (privileged labels of 0 steps at truly occupied points, which collision
replay never has; `crjax.train.TrainConfig`), the same budget. If it meets the main
goal (DF MAE at most 0.5 x chance), the missing labels are what limits the method at
this budget; if not, its breakdown says which points even those labels leave wrong.

    found = stage(out, results, data_dir, frames, grid, say, cls_config)   # resumable
    lines = report_lines(found) + why_goals(found, chance_mae, zero_mae)
    heads = headings(out, results, data_dir, say)                      # resumable
    lines = why_trends(found, heads, results, all_free_iou)

`why_trends` explains the two trends that fail on the CPU-scale suite: angle conditioning
(from the heading information of the angle and no-angle runs and their breakdowns) and
the supervised upper bound (from its own floorplan against calling every point free, at
the learning rate chosen on validation, `paper_budget.LR_CHOICE`).
"""
from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Callable

from crjax.atomic import atomic_write_bytes
from crjax.report.paper_budget import trained_result

RUNS = ("cls", "l1", "cls_noangle")  # the main method, regression, the angle ablation
HEADING_RUNS = ("cls", "cls_noangle")  # `evaluate.heading` behind the angle trend
HEADING_FILE = "heading_val.json"  # in runs/<name>/eval/
OCC_RUN = "cls_occupied"  # the targeted experiment (module docstring)
OCC_POINTS = 32  # its privileged points per frame, beside the method's own
FILE = "breakdown_test.json"  # in runs/<name>/eval/
RULES_FILE = "decode_rules_test.json"  # in runs/<name>/eval/, the budget study's runs
MAX_GRID = 32  # the per-heading distributions of every frame stay in memory


def _file(out: Path, name: str) -> Path:
    return Path(out) / "runs" / name / "eval" / FILE


def occupied_config(cls_config):
    return dataclasses.replace(cls_config, occupied_points=OCC_POINTS)


def occupied_run(out: Path, cls_config) -> tuple[Path, object]:
    """(run directory, config) of the OCC_RUN experiment."""
    return Path(out) / "runs" / OCC_RUN, occupied_config(cls_config)


def train_occupied(out: Path, cls_config, data_dir: Path, frames: int, grid: int,
                   progress: bool, say) -> dict:
    """Train (or resume) and evaluate the OCC_RUN experiment; its test result."""
    wd, cfg = occupied_run(out, cls_config)
    return trained_result(wd, cfg, data_dir, frames, grid, progress, say,
                          f"occupancy experiment: train {OCC_RUN} ({OCC_POINTS} "
                          f"privileged points a frame)")


def stage(out: Path, res: dict, data_dir: Path, frames: int, grid: int,
          say: Callable[[str], None], cls_config=None, progress: bool = False) -> dict:
    """{run: breakdown} of the RUNS evaluated in `res` (their `evaluate_run` results) on
    the suite's test frames of `data_dir`, on a grid of at most MAX_GRID; kept in
    runs/<name>/eval/FILE and redone only for another checkpoint, frame count or grid.
    With `cls_config` (and cls evaluated), the OCC_RUN experiment is trained and broken
    down too."""
    n = min(int(grid), MAX_GRID)
    res = dict(res)
    if cls_config is not None and "cls" in res:
        res[OCC_RUN] = train_occupied(out, cls_config, data_dir, frames, grid, progress, say)
    return {name: kept_breakdown(Path(out) / "runs" / name, res[name], data_dir, frames,
                                 n, say) for name in RUNS + (OCC_RUN,) if name in res}


def kept_breakdown(wd: Path, result: dict, data_dir: Path, frames: int, grid: int,
                   say: Callable[[str], None]) -> dict:
    """The breakdown of the run in `wd` (evaluated as `result`) on `frames` test frames
    of `data_dir` on a grid x grid grid, kept in wd/eval/FILE and redone only for
    another checkpoint, frame count or grid."""
    from crjax.evaluate.breakdown import error_breakdown

    f = Path(wd) / "eval" / FILE
    old = json.loads(f.read_text()) if f.is_file() else None
    if old and (old.get("step"), old.get("frames"), old.get("grid")) == (
            result.get("step"), result.get("frames"), grid):
        return old
    say(f"error breakdown of {Path(wd).name}")
    done = error_breakdown(wd, data_dir, frames=frames, grid=grid)
    atomic_write_bytes(f, (json.dumps(done, indent=1) + "\n").encode())
    return done


def kept_rules(wd: Path, result: dict, data_dir: Path, frames: int, grid: int,
               say: Callable[[str], None]) -> dict:
    """`evaluate.heading.decode_rules` of the run in `wd` (evaluated as `result`), kept
    in wd/eval/RULES_FILE and redone only for another checkpoint, frame count or grid."""
    from crjax.evaluate.heading import decode_rules

    f = Path(wd) / "eval" / RULES_FILE
    old = json.loads(f.read_text()) if f.is_file() else None
    if old and "chosen" in old and (old.get("step"), old.get("frames"), old.get("grid")) == (
            result.get("step"), result.get("frames"), grid):  # (older files: no per frame)
        return old
    say(f"decoding rules of {Path(wd).name}")
    done = decode_rules(wd, data_dir, frames=frames, grid=grid)
    atomic_write_bytes(f, (json.dumps(done, indent=1) + "\n").encode())
    return done


def budget_stage(out: Path, cls_config, budget_res: dict, data_dir: Path, frames: int,
                 grid: int, say: Callable[[str], None]) -> dict:
    """{budget: {"breakdown", "rules", "depthmap"}} of every budget run of the budget
    study (`paper_budget.stage_budget`'s results; `cls_config`: the main config, whose
    budget is the cls run's), on the suite's test frames of `data_dir` and a grid of at
    most MAX_GRID, each kept beside the run's evaluation; "depthmap": the simulated
    depthmap on the same frames and grid (`paper_decoding.kept_depthmap`)."""
    from crjax.report.paper_budget import budget_dirs
    from crjax.report.paper_decoding import kept_depthmap

    n = min(int(grid), MAX_GRID)
    dirs = budget_dirs(out, cls_config.steps, budget_res)
    dm = kept_depthmap(out, data_dir, cls_config, frames, n, say) if budget_res else None
    return {b: {"breakdown": kept_breakdown(dirs[b], r, data_dir, frames, n, say),
                "rules": kept_rules(dirs[b], r, data_dir, frames, n, say), "depthmap": dm}
            for b, r in sorted(budget_res.items())}


def existing_budget(out: Path, budget_res: dict) -> dict:
    """{budget: {"breakdown", "rules", "depthmap" (None if not kept)}} of the budget runs
    whose files both exist."""
    from crjax.report.paper_decoding import existing_depthmap

    found = {}
    for b, r in sorted(budget_res.items()):
        wd = Path(r["run"])
        f, g = wd / "eval" / FILE, wd / "eval" / RULES_FILE
        if f.is_file() and g.is_file():
            rules = json.loads(g.read_text())
            found[b] = {"breakdown": json.loads(f.read_text()), "rules": rules,
                        "depthmap": existing_depthmap(out, rules.get("grid", MAX_GRID))}
    return found


def budget_table(detail: dict, res: dict) -> str:
    """Markdown: per budget, the test DF MAE by the paper's decoding rule and by the
    mean over headings (each on the breakdown's frames and grid), the parts of the
    paper rule's MAE, the AUROC of "free" and the floor IoU (`res`: {budget: test
    result})."""
    from crjax.report.paper_decoding import chosen_cell

    lines = ["| steps | DF MAE, paper's rule | mean over headings | chosen on val: / "
             "depthmap | occupied | visible free | occluded free (predicting 0's) | AUROC "
             "of free (visibility alone) | floor IoU |", "|---|---|---|---|---|---|---|---|---|"]
    for b, d in sorted(detail.items()):
        rules, rows = d["rules"]["rules"], d["breakdown"]["rows"]
        a, parts = d["breakdown"]["free_auroc"], rows[1]["parts"]
        iou = (res.get(b) or {}).get("metrics", {}).get("iou")
        lines.append("| " + " | ".join([
            str(b), f"{rules['paper']['mae']:.3f}", f"{rules['mean over headings']['mae']:.3f}",
            chosen_cell(d["rules"], d.get("depthmap")),
            f"{parts['occupied']:.3f}", f"{parts['visible free']:.3f}",
            f"{parts['occluded free']:.3f} ({rows[0]['parts']['occluded free']:.3f})",
            f"{a['the run']:.3f} ({a['visible in the frame']:.3f})",
            "-" if iou is None else f"{iou:.3f}"]) + " |")
    return "\n".join(lines)


def existing(out: Path) -> dict:
    """{run: breakdown} of the RUNS whose breakdown file exists (a partial run's report)."""
    return {n: json.loads(_file(out, n).read_text()) for n in RUNS + (OCC_RUN,)
            if _file(out, n).is_file()}


def why_goals(found: dict, chance, zero) -> list[str]:
    """The main run's breakdown as one statement under its goals (none without it)."""
    b = found.get("cls")
    if not b or not chance or not zero:
        return []
    own, known = b["rows"][1]["mae"], b["rows"][-1]["mae"]
    a = b["free_auroc"]
    return [f"- Why (`crjax breakdown`, {b['frames']} test frames on a {b['grid']} x "
            f"{b['grid']} grid): the run's DF MAE there is {own:.3f} m; with the "
            f"occupancy known its own distributions decode to {known:.3f} m "
            f"({known / chance:.2f} x chance, {known / zero:.2f} x predicting 0). The "
            "gap is the occupied points, which collision replay never labels: the run "
            f"tells free from occupied points with AUROC {a['the run']:.3f}, against "
            f"{a['visible in the frame']:.3f} for visibility alone."
            ] + _occupied_lines(found, b, chance)


def against_depthmap(res: dict, published: dict, published_chance: float,
                     name: str = "cls") -> list[str]:
    """The main run against the simulated depthmap (the visible floor exactly, no
    learning) on the same test frames, beside the same comparison in the paper: how far
    the method is from what the view shows, and how much of the square's DF the view
    shows in these homes. One statement (none without both per-frame results).

    res: {run: `evaluate_run` result} with "depthmap"; published: the paper's Table 1
    ({run: dict(mae, iou)}, with "depthmap"); published_chance: its chance MAE."""
    from crjax.evaluate.metrics import paired_bootstrap_mean_diff, paired_bootstrap_ratio

    a, d = ((res.get(k) or {}).get("per_frame") or {} for k in (name, "depthmap"))
    if ("chance_abs_err" not in d or "abs_err" not in a
            or len(a["count"]) != len(d["count"])
            or any(res[name].get(k) != res["depthmap"].get(k) for k in ("frames", "seed"))):
        return []
    ratio = paired_bootstrap_ratio(a["abs_err"], a["count"], d["abs_err"], d["count"])
    iou = paired_bootstrap_mean_diff(a["iou"], d["iou"])
    own = paired_bootstrap_ratio(d["abs_err"], d["count"], d["chance_abs_err"], d["count"])
    p, pd = published[name], published["depthmap"]
    p_ratio, p_own = p["mae"] / pd["mae"], pd["mae"] / published_chance
    ci = lambda c, k, f: (f"{c[k]:{f}} (95 % interval [{c['lo']:{f}}, "  # noqa: E731
                          f"{c['hi']:{f}}])")
    return [f"- Against the simulated depthmap (the visible floor exactly, no learning; "
            f"{ratio['frames']} shared test frames), as the paper measured both: DF MAE "
            f"of {name} / depthmap = {ci(ratio, 'ratio', '.2f')} against the paper's "
            f"{p['mae']:.2f} / {pd['mae']:.2f} = {p_ratio:.2f}; floor IoU of {name} minus "
            f"the depthmap's (per frame, {iou['frames']} frames where both are defined) = "
            f"{ci(iou, 'diff', '+.3f')} against the paper's {p['iou'] - pd['iou']:+.2f}. "
            f"The depthmap itself is at {ci(own, 'ratio', '.2f')} x chance here, "
            f"against {p_own:.2f} x in Gibson: the view shows less of the square's "
            f"DF in these homes. A model as far from the depthmap as the paper's would be "
            f"at {p_ratio * own['ratio']:.2f} x chance; the goal (0.5 x) asks for "
            f"{0.5 / own['ratio']:.2f} x the depthmap's MAE."]


def _occupied_lines(found: dict, b: dict, chance: float) -> list[str]:
    """The targeted experiment's statement: are the missing labels enough to explain the
    main run's shortfall (its DF MAE against the goal, 0.5 x chance)? None without it."""
    o = found.get(OCC_RUN)
    if not o:
        return []
    a, a0 = o["free_auroc"]["the run"], b["free_auroc"]["the run"]
    run, run0, zero = o["rows"][1], b["rows"][1], o["rows"][0]
    part = lambda r, c: r["parts"][c]  # noqa: E731
    goal = 0.5 * chance
    if run["mae"] <= goal:
        verdict = ("so the labels collision replay lacks are what limits the method "
                   "at this budget, not the encoder")
    else:
        verdict = "so the missing labels explain only part of the gap"
        if part(run, "occluded free") >= 0.9 * part(zero, "occluded free"):
            verdict += (": even with them the model does not tell occluded free points "
                        "from occupied ones at this budget (their part stays within 10 % "
                        "of that of predicting 0)")
    return [f"- Encoder or labels (`{OCC_RUN}`: the same model and budget, with "
            f"{OCC_POINTS} privileged labels a frame of 0 steps at truly occupied points): "
            f"DF MAE {run['mae']:.3f} m against {run0['mae']:.3f} m for the main run (goal "
            f"{goal:.3f}), AUROC of free {a:.3f} against {a0:.3f}. Its parts: occupied "
            f"{part(run, 'occupied'):.3f} (main run {part(run0, 'occupied'):.3f}), visible "
            f"free {part(run, 'visible free'):.3f} ({part(run0, 'visible free'):.3f}), "
            f"occluded free {part(run, 'occluded free'):.3f} "
            f"({part(run0, 'occluded free'):.3f}; predicting 0 "
            f"{part(zero, 'occluded free'):.3f}), {verdict}."]


def headings(out: Path, res: dict, data_dir: Path, say: Callable[[str], None],
             frames: int = 256, grid: int = MAX_GRID) -> dict:
    """{run: `evaluate.heading.heading_information`, with the angle run's
    `decode_rules` on the suite's `frames` test frames under "decode"} of the
    HEADING_RUNS evaluated in `res`, kept in runs/<name>/eval/HEADING_FILE and redone
    only for another checkpoint or frame count."""
    from crjax.evaluate.heading import decode_rules, heading_information

    done = {}
    for name in HEADING_RUNS:
        if name not in res:
            continue
        f = Path(out) / "runs" / name / "eval" / HEADING_FILE
        old = json.loads(f.read_text()) if f.is_file() else None
        angle = name == "cls"
        if old and old.get("step") == res[name].get("step") and (
                not angle or (old.get("decode") or {}).get("frames") == res[name].get("frames")):
            done[name] = old
            continue
        say(f"heading information of {name}")
        wd = Path(out) / "runs" / name
        done[name] = heading_information(wd, data_dir)
        if angle:
            done[name]["decode"] = decode_rules(wd, data_dir, frames=frames,
                                                grid=min(int(grid), MAX_GRID))
        atomic_write_bytes(f, (json.dumps(done[name], indent=1) + "\n").encode())
    return done


def existing_headings(out: Path) -> dict:
    files = {n: Path(out) / "runs" / n / "eval" / HEADING_FILE for n in HEADING_RUNS}
    return {n: json.loads(f.read_text()) for n, f in files.items() if f.is_file()}


def why_trends(found: dict, heads: dict, res: dict, all_free_iou) -> list[str]:
    """Why the angle and supervised trends fail where they do (none where they hold or
    where what explains them is missing)."""
    out = []
    a, n = heads.get("cls"), heads.get("cls_noangle")
    mae = {k: (res.get(k) or {}).get("metrics", {}).get("mae") for k in ("cls", "cls_noangle")}
    if a and n and None not in mae.values() and mae["cls"] >= mae["cls_noangle"]:
        line = (f"Why angle does not help (`crjax.evaluate.heading`, the val samples): the "
                f"angle model uses the heading, its NLL is {a['nll_true']:.3f} with the true "
                f"headings and {a['nll_random']:.3f} with random ones, against "
                f"{n['nll_true']:.3f} for the no-angle model, so the gain is lost when the "
                "distributions are decoded into a DF")
        b, c = found.get("cls"), found.get("cls_noangle")
        if b and c:
            pv = lambda x: x["rows"][1]["parts"]["visible free"]  # noqa: E731
            rest = lambda x: x["rows"][1]["mae"] - pv(x)  # noqa: E731
            line += (f" (the visible free part of the DF MAE: {pv(b):.3f} with angle, "
                     f"{pv(c):.3f} without; the occupied and occluded free parts together: "
                     f"{rest(b):.3f} and {rest(c):.3f})")
        d = a.get("decode") or {}
        if d.get("rules"):
            mean, paper = d["rules"]["mean over headings"]["mae"], d["rules"]["paper"]["mae"]
            line += (f". Decoded with the headings' distributions averaged first (epsilon "
                     f"chosen again on val), its test DF MAE is {mean:.3f} m instead of "
                     f"{paper:.3f} m by the paper's rule ({d['frames']} frames, {d['grid']} x "
                     f"{d['grid']} grid), against {mae['cls_noangle']:.3f} m for the no-angle "
                     "model: the max over headings of the paper's rule is what puts the "
                     "angle model behind")
        out.append(line + ".")
    sup = res.get("supervised") or {}
    best = min((v for v in mae.values() if v is not None), default=None)
    m = sup.get("metrics", {})
    if m.get("iou") is not None and all_free_iou and best is not None \
            and m.get("mae", 0) > best:
        out.append(_why_supervised(sup, all_free_iou, best))
    return out


def _why_supervised(sup: dict, all_free_iou: float, best: float) -> str:
    """The supervised line of `why_trends`: its floorplan against calling everything
    free, at the learning rate chosen on validation where it was (`paper_budget.LR_CHOICE`)."""
    chosen = (sup.get("lr_choice") or {}).get("runs", {})
    m = sup["metrics"]
    lr = (f" at the best of {len(chosen)} learning rates on validation" if len(chosen) > 1
          else "")
    return (f"Why supervised is no upper bound: its floorplan{lr} has IoU {m['iou']:.3f} "
            f"against {all_free_iou:.3f} for calling every point free (recall "
            f"{m.get('recall', float('nan')):.2f}, precision "
            f"{m.get('precision', float('nan')):.2f}), and its DF MAE is {m['mae']:.3f} m "
            f"against {best:.3f} for the best collision-replay model: with dense labels at "
            "every point, the encoder-decoder has learned little occupancy at this budget.")


def report_lines(found: dict) -> list[str]:
    """The report's "Where the error comes from" section (none without breakdowns)."""
    from crjax.evaluate.breakdown import format_breakdown

    if not found:
        return []
    lines = ["## Where the error comes from (`crjax breakdown`)", "",
             "The DF MAE split into the parts of occupied, visible free and occluded free "
             "points, beside the same run's DF with the occupancy known (0 at every truly "
             "occupied point; epsilon chosen again on val). Collision replay labels only "
             "points the agent stood on, so a model must infer occupied points from the "
             "image alone; the AUROC line says how well it tells them from free ones, "
             "against what visibility alone tells.", ""]
    for name, b in found.items():
        what = " (the diagnostic: privileged occupancy labels, not the method)" * (
            name == OCC_RUN)
        lines += [f"**{name}**{what}: " + format_breakdown(b), ""]
    return lines
