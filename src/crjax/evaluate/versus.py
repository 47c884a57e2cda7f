"""A result against the trivial baselines beside it, with paired intervals over frames:
what `crjax eval` prints under its table.

    print(versus_baselines(evaluate_run(run, data)))
    # DF MAE / predicting 0 = 0.81 [0.77, 0.86], / chance = 0.58 [0.53, 0.62]; floor IoU
    # minus calling everything free = +0.007 [+0.001, +0.013] (95 % paired bootstrap over
    # 256 frames)

The ratios pool |error| and points over the frames (as the MAE does); the IoU difference
is the mean over frames where both are defined. A ratio whose interval holds 1 (or a
difference whose interval holds 0) has not been shown to beat that baseline.
"""
from __future__ import annotations

from .metrics import paired_bootstrap_mean_diff, paired_bootstrap_ratio


def _ci(r: dict, key: str, fmt: str) -> str:
    return f"{r[key]:{fmt}} [{r['lo']:{fmt}}, {r['hi']:{fmt}}]"


def versus_baselines(res: dict, samples: int = 2000, seed: int = 0) -> str:
    """One line (module docstring) from an `evaluate_run` result's per_frame sums; "" when
    it has none."""
    pf = res.get("per_frame") or {}
    if not pf.get("count") or "zero_abs_err" not in pf:
        return ""
    kw = dict(samples=samples, seed=seed)
    zero = paired_bootstrap_ratio(pf["abs_err"], pf["count"], pf["zero_abs_err"], pf["count"],
                                  **kw)
    chance = paired_bootstrap_ratio(pf["abs_err"], pf["count"], pf["chance_abs_err"],
                                    pf["count"], **kw)
    line = (f"DF MAE / predicting 0 = {_ci(zero, 'ratio', '.2f')}, / chance = "
            f"{_ci(chance, 'ratio', '.2f')}")
    try:
        iou = paired_bootstrap_mean_diff(pf["iou"], pf["all_free_iou"], **kw)
    except (KeyError, ValueError):  # egocentric, or no frame with both defined
        iou = None
    if iou is not None:
        where = "" if iou["frames"] == zero["frames"] else f" (on {iou['frames']} frames)"
        line += f"; floor IoU minus calling everything free = {_ci(iou, 'diff', '+.3f')}{where}"
    return line + f" (95 % paired bootstrap over {zero['frames']} frames)"
