"""Markdown tables of evaluation results (`run.evaluate_run`,
`depthmap.evaluate_depthmap`): `format_table`, one row per result."""
from __future__ import annotations

import math
from pathlib import Path


def _fmt(x, digits=3) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    return f"{x:.{digits}f}"


def _model_name(r: dict) -> str:
    return f"{r['task']}/{r['loss']}" if r.get("loss") else str(r["task"])


def format_table(results) -> str:
    """Markdown table of one or several `evaluate_run` / `evaluate_depthmap` results, one
    row each; a leading "method" column when any result names its method (rows without
    one show their task/loss there)."""
    if isinstance(results, dict):
        results = [results]
    with_method = any(r.get("method") for r in results)
    head = ["run", "model", "split", "frames", "MAE", "RMSE", "% <= 0.25 m", "over",
            "floor IoU", "pooled IoU", "occl.+free MAE (share)", "chance MAE", "all-0 MAE",
            "covered"]
    if with_method:
        head = ["method"] + head
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in results:
        m, o = r["metrics"], r.get("occluded_free")
        occ = f"{_fmt(o['mae'])} ({_fmt(o['share'], 2)})" if o else "-"
        run = Path(r["run"]).name if r.get("run") else "-"
        row = [run, _model_name(r), r["split"], str(r["frames"]),
               _fmt(m["mae"]), _fmt(m["rmse"]), _fmt(m["within"]), _fmt(m["overestimate"]),
               _fmt(m.get("iou")), _fmt(m.get("pooled_iou")), occ, _fmt(r["chance"]["mae"]),
               _fmt((r.get("zero") or {}).get("mae")), _fmt(r.get("covered_fraction"))]
        if with_method:
            row = [r.get("method") or _model_name(r)] + row
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)
