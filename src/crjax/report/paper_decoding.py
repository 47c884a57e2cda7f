"""The budget study's decoding chosen on validation against the simulated depthmap on
the same test frames and grid: the goal that the method, decoded as its validation
split says (`evaluate.heading.decode_rules`: the paper's rule or the headings averaged
first), is at most GOAL x the depthmap's DF MAE, i.e. sees past the visible floor.

    dm = kept_depthmap(out, data_dir, cls_config, frames, grid, say)   # report/, kept
    cell = chosen_cell(rules, dm)       # "mean over headings: 0.98 [0.93, 1.03]"
    line = goal_line(detail)            # the largest budget's verdict, or None
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Callable

GOAL = 0.9
"""The decoding chosen on validation: at most this many times the depthmap's DF MAE."""
DEPTHMAP_FILE = "depthmap_grid{n}.json"
"""In OUT/report/: the simulated depthmap on the budget breakdown's grid."""


def kept_depthmap(out: Path, data_dir: Path, cls_config, frames: int, grid: int,
                  say: Callable[[str], None]) -> dict:
    """`evaluate_depthmap` of the test split on `frames` frames and a grid x grid grid
    (the remote runs' camera and square, `cls_config`'s), kept in OUT/report and redone
    only for another frame count or grid."""
    from crjax.evaluate.depthmap import evaluate_depthmap

    old = existing_depthmap(out, grid)
    if old and (old.get("frames"), old.get("grid")) == (frames, grid):
        return old
    say(f"the simulated depthmap on the {grid} x {grid} grid")
    return evaluate_depthmap(data_dir, camera=cls_config.camera,
                             replay=cls_config.replay_config(), frames=frames, grid=grid,
                             out=_depthmap_file(out, grid), progress=False)


def _depthmap_file(out: Path, grid: int) -> Path:
    return Path(out) / "report" / DEPTHMAP_FILE.format(n=int(grid))


def existing_depthmap(out: Path, grid: int) -> dict | None:
    """The kept depthmap on the grid x grid grid (None: none kept)."""
    f = _depthmap_file(out, grid)
    return json.loads(f.read_text()) if f.is_file() else None


def chosen_ratio(rules: dict, dm: dict | None) -> dict | None:
    """The paired bootstrap ratio (`paired_bootstrap_ratio`) of the chosen rule's test DF
    MAE over the depthmap's on the same frames and grid; None where either lacks its
    per-frame errors or they differ in frames or grid."""
    from crjax.evaluate.metrics import paired_bootstrap_ratio

    chosen = rules.get("chosen")
    pf = (rules.get("rules", {}).get(chosen) or {}).get("per_frame")
    d = (dm or {}).get("per_frame") or {}
    same = dm is not None and all(rules.get(k) == dm.get(k) for k in ("frames", "grid", "seed"))
    if not (pf and "abs_err" in d and same and len(pf["abs_err"]) == len(d["abs_err"])):
        return None
    return paired_bootstrap_ratio(pf["abs_err"], pf["count"], d["abs_err"], d["count"])


def chosen_cell(rules: dict, dm: dict | None) -> str:
    """The table cell: the rule chosen on validation and its MAE over the depthmap's."""
    ci = chosen_ratio(rules, dm)
    if ci is None:
        return "-"
    return f"{rules['chosen']}: {ci['ratio']:.2f} [{ci['lo']:.2f}, {ci['hi']:.2f}]"


def goal_line(detail: dict) -> str | None:
    """The goal at the largest budget of `detail` ({budget: {"rules", "depthmap"}}) in
    words, or None where it cannot be measured."""
    if not detail:
        return None
    b = max(detail)
    d = detail[b]
    ci = chosen_ratio(d["rules"], d.get("depthmap"))
    if ci is None:
        return None
    ok = "holds" if ci["hi"] <= GOAL else "does NOT hold"
    dm_mae = sum(d["depthmap"]["per_frame"]["abs_err"]) / sum(d["depthmap"]["per_frame"]["count"])
    rule = d["rules"]["chosen"]
    return (f"At the largest budget ({b} steps) the decoding chosen on validation "
            f"({rule}) reaches test DF MAE {d['rules']['rules'][rule]['mae']:.3f} m against "
            f"{dm_mae:.3f} for the simulated depthmap on the same {ci['frames']} frames and "
            f"grid: {ci['ratio']:.2f}x (95 % interval [{ci['lo']:.2f}, {ci['hi']:.2f}]); "
            f"the goal (at most {GOAL}x, the model sees past the visible floor) {ok}.")
