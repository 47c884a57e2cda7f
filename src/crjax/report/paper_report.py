"""The reproduction suite's report (`crjax.report.paper`): OUT/report/README.md with the
homes' statistics, the tables, goals and trends, the breakdowns, topography, the budget
study, learning curves (`curves_figure`), figures and the time each stage took."""
from __future__ import annotations

import json
from pathlib import Path

from crjax.atomic import atomic_write_bytes
from crjax.report import paper_breakdown, paper_budget, paper_decoding
from crjax.report.paper_plan import (
    EGO_RUNS,
    PUBLISHED,
    PUBLISHED_CHANCE_MAE,
    RUNS,
    data_specs,
    get_scale,
)
from crjax.report.paper_tables import TOPO_GOAL, fmt, goals, reference


def curves_figure(out: Path, path: Path) -> str | None:
    """learning_curves.png: validation DF MAE per step of every run of the suite (one
    panel each), with the all-zero MAE on the same validation points."""
    from crjax.report.plots import df_curve, new_figure, save_png

    curves = [(r, paper_budget.read_curve(out / "runs" / r.name)) for r in RUNS + EGO_RUNS]
    curves = [(r, c) for r, c in curves if c]
    if not curves:
        return None
    cols = 4
    rows = -(-len(curves) // cols)
    fig = new_figure(4.0 * cols, 3.0 * rows)
    axes = fig.subplots(rows, cols, squeeze=False, gridspec_kw={"hspace": 0.6, "wspace": 0.35})
    for ax, (r, c) in zip(axes.ravel(), curves, strict=False):  # the grid may have spare axes
        df_curve(ax, c, label=r.name)
        ax.set_title(f"{r.name}: {r.method}", fontsize=9)
    for ax in axes.ravel()[len(curves):]:
        ax.axis("off")
    return save_png(fig, path, 90)


def _report_homes(extra: dict) -> list[str]:
    from crjax.report import stats

    if not extra.get("stats"):
        return []
    return ["## The homes: statistics of the evaluation square", "",
            f"`crjax stats` of each dataset ({extra['homes']!r} homes), over the frames "
            "the methods are scored on, beside the paper's Gibson figures. Chance MAE is "
            "the MAE of predicting the training-set mean DF; the all-zero MAE is the "
            "mean DF.", "", stats.format_table(extra["stats"]),
            "![DF histogram](df_hist.png)", ""]


def _report_budget(extra: dict) -> list[str]:
    res = extra.get("budget") or {}
    if not res:
        return []
    rows = paper_budget.summary(res)
    any_r = next(iter(res.values()))
    zero = (any_r.get("zero") or {}).get("mae")
    chance = (any_r.get("chance") or {}).get("mae")
    flat = paper_budget.flattens_at(rows)
    lines = ["## Budget study (classification, angle, noise)", "",
             "Each budget is a run of its own with the paper's schedule stretched to it; "
             "test DF MAE on the suite's test frames.", "",
             paper_budget.table(rows, zero, chance), ""]
    pct = f"{100 * paper_budget.FLAT_GAIN:.0f} %"
    if flat is not None:
        lines.append(f"The curve flattens after {flat} steps: every doubling of the budget "
                     f"beyond it gains less than {pct} of MAE.")
    elif len(rows) < 2:
        lines.append(f"Only {len(rows)} budget evaluated so far: the curve needs at least "
                     "two (re-run the command to continue).")
    else:
        lines.append(f"The curve has not flattened within the budgets tried: the doubling "
                     f"to {rows[-1]['steps']} steps still gained "
                     f"{100 * rows[-1]['gain_over_previous']:.1f} % of MAE (flat: under "
                     f"{pct} at every further doubling).")
    main = extra["main_steps"]
    lines.append(f"The suite's runs train {main} steps (the main config's budget)" + (
        "; a longer budget still pays here, at a cost in time proportional to it for every "
        "run of the suite." if flat is None or flat > main else "."))
    detail = extra.get("budget_detail") or {}
    if detail:
        d = next(iter(detail.values()))["breakdown"]
        lines += ["", f"Where each budget's error comes from ({d['frames']} test frames on a "
                  f"{d['grid']} x {d['grid']} grid, `crjax breakdown`): the DF MAE decoded by "
                  "the paper's rule (the max over headings) and with the headings' "
                  "distributions averaged first (epsilon chosen on val for each), the "
                  "rule of the two that validation chooses with its MAE over the "
                  "simulated depthmap's on the same frames and grid (paired 95 % "
                  "interval), the paper rule's MAE in the parts of occupied, visible "
                  "free and occluded free points, and the AUROC with which the run's "
                  "expected steps tell free from occupied points.", "",
                  paper_breakdown.budget_table(detail, res)]
        goal = paper_decoding.goal_line(detail)
        lines += [] if goal is None else ["", goal]
    lines += [""] + extra.get("lr_lines", []) + ["![budget study](budget.png)", ""]
    return lines


def _intro(scale, grid, extra: dict, missing) -> list[str]:
    spec = data_specs(scale, extra.get("homes", "gibson"))["noise"]
    sp, cfg, s = spec["splits"], spec["config"], get_scale(scale)
    lines = [f"# Collision Replay with crjax: reduced-scale reproduction ({scale} scale)", "",
             f"Procedural homes (the {extra.get('homes', 'gibson')!r} preset) instead of "
             f"Gibson scans ({sp['train']}/{sp['val']}/"
             f"{sp['test']} scenes, {cfg.walks_per_scene} walks x {cfg.steps} steps each); "
             "networks and training length per "
             f"experiments/configs/{s.configs}/"
             f"{' shrunk to a smoke test' if s.base == 'tiny' else ''}"
             f"{f', every run at {s.steps_factor} times its steps' if s.steps_factor > 1 else ''}"
             ". All methods are "
             "scored on the same test frames (the noisy dataset's test split; ground truth "
             f"from the scenes), on the {grid} x {grid} grid of the 4 m x 4 m square "
             "1.5-5.5 m in front of the camera, covered points only.", ""]
    lines += _report_homes(extra)
    if missing:
        lines += [f"**Partial run**: not yet trained/evaluated: {', '.join(missing)} "
                  "(re-run the command to continue; one run with `--runs` leaves the "
                  "others out).", ""]
    return lines


def _tables(md1, md2, chance, zero, all_free, extra: dict) -> list[str]:
    lines = ["## Table 1: remote prediction (distance function in m, floorplan IoU)", "", md1, "",
             f"Chance (training-set mean): MAE {fmt(chance, 3)} m (paper: {PUBLISHED_CHANCE_MAE}). "
             f"Predicting DF = 0 everywhere: MAE {fmt(zero, 3)} m (the ground-truth DF is 0 "
             "at most points of the square in these homes; the paper gives no such figure). "
             f"Calling every covered point free: floor IoU {fmt(all_free, 3)}.", ""]
    lines += extra.get("other_lines") or []
    lines += ["## Egocentric prediction (32 x 32 RGB)", "", md2, ""]
    return lines


def _claims(res, statements, chance, zero, all_free, extra: dict) -> list[str]:
    lines = ["## The main method against the trivial baselines", ""]
    lines += [f"- {s}" for s in goals(res)]
    lines += paper_breakdown.why_goals(extra.get("breakdown") or {}, chance, zero)
    lines += paper_breakdown.against_depthmap(res, PUBLISHED, PUBLISHED_CHANCE_MAE)
    lines += ["", "## Trends (checked on our numbers)", ""]
    lines += [f"- {s}" for s in statements]
    lines += [f"- {s}" for s in paper_breakdown.why_trends(
        extra.get("breakdown") or {}, extra.get("headings") or {}, res, all_free)]
    lines += [f"- {s}" for s in paper_budget.choice_lines(res) if s]
    lines += [""] + paper_breakdown.report_lines(extra.get("breakdown") or {})
    return lines + (extra.get("scaled_lines") or [])


def _topography(topo) -> list[str]:
    if not topo:
        return []
    lines = ["", "## Topography (AUROC of 'same location type', JS divergence "
             "minimised over rotation)", "", "```", json.dumps(
                 {k: v for k, v in topo.items() if not isinstance(v, (list, dict))
                  or k in ("auroc", "type_counts")}, indent=1, default=float), "```",
             "Points are drawn balanced over the location types (up to 3 per type and "
             "frame); an AUROC involving a type with few points (see type_counts) is "
             "a rough figure.",
             "Paper: 0.72 over all five types, 0.87 open vs crowded, 0.55 wall vs corner."]
    a = (topo.get("auroc") or {}).get("all")
    if a is not None:
        lines += ["", f"AUROC over all location types {a:.3f}; goal >= {TOPO_GOAL}: "
                  f"{'holds' if a >= TOPO_GOAL else 'does NOT hold'}."]
    return lines


def _figures_and_time(extra: dict, figs, timing) -> list[str]:
    lines = []
    if extra.get("curves"):
        lines += ["## Learning curves", "", "Validation DF MAE (decoded on 64 fixed val "
                  "frames, 32 x 32 grid, decoding choices made on the same frames) at "
                  "every evaluation of every run.", "", "![learning curves](learning_curves.png)"]
    if figs:
        lines += ["", "## Figures", ""] + [f"![{Path(f).stem}]({Path(f).name})" for f in figs]
    total = sum(v for v in timing.values() if isinstance(v, (int, float)))
    lines += ["", "## Time (s)", "",
              f"Total {total:.0f} s = {total / 3600:.2f} h of wall time over every session of "
              "this output directory (a stage that was interrupted and resumed counts the "
              "attempt that finished it, not the time before the interruption; an evaluation "
              "redone under newer rules counts its last attempt).",
              "", "```", json.dumps(timing, indent=1), "```"]
    return lines


def write_report(rep: Path, scale, md1, md2, statements, res, topo, figs, timing, missing,
                 grid, extra: dict | None = None) -> None:
    """OUT/report/README.md: the intro and the homes, the tables, the goals and trends,
    topography, the budget study, learning curves, figures and the time taken."""
    extra = extra or {}
    chance = reference(res, "chance", "mae")
    zero = reference(res, "zero", "mae")
    all_free = reference(res, "all_free", "iou")
    lines = _intro(scale, grid, extra, missing)
    lines += _tables(md1, md2, chance, zero, all_free, extra)
    lines += _claims(res, statements, chance, zero, all_free, extra)
    lines += _topography(topo)
    lines += [""] + _report_budget(extra)
    lines += _figures_and_time(extra, figs, timing)
    atomic_write_bytes(rep / "README.md", ("\n".join(lines) + "\n").encode())
