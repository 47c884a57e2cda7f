"""The paper suite's error breakdown (`crjax paper`, stage 4): where the DF error of the
main runs comes from (`crjax.evaluate.breakdown`), kept beside their evaluations and
written into the report, with one "why" statement under the main method's goals.

    found = stage(out, results, data_dir, frames, grid, say)   # resumable
    lines = report_lines(found) + why_goals(found, chance_mae, zero_mae)
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Callable

from .atomic import atomic_write_bytes

RUNS = ("cls", "l1")  # the main method and its regression counterpart
FILE = "breakdown_test.json"  # in runs/<name>/eval/
MAX_GRID = 32  # the per-heading distributions of every frame stay in memory


def _file(out: Path, name: str) -> Path:
    return Path(out) / "runs" / name / "eval" / FILE


def stage(out: Path, res: dict, data_dir: Path, frames: int, grid: int,
          say: Callable[[str], None]) -> dict:
    """{run: breakdown} of the RUNS evaluated in `res` (their `evaluate_run` results) on
    the suite's test frames of `data_dir`, on a grid of at most MAX_GRID; kept in
    runs/<name>/eval/FILE and redone only for another checkpoint, frame count or grid."""
    from .evaluate.breakdown import error_breakdown

    n = min(int(grid), MAX_GRID)
    done = {}
    for name in RUNS:
        if name not in res:
            continue
        f = _file(out, name)
        old = json.loads(f.read_text()) if f.is_file() else None
        want = (res[name].get("step"), res[name].get("frames"), n)
        if old and (old.get("step"), old.get("frames"), old.get("grid")) == want:
            done[name] = old
            continue
        say(f"error breakdown of {name}")
        done[name] = error_breakdown(Path(out) / "runs" / name, data_dir, frames=frames, grid=n)
        atomic_write_bytes(f, (json.dumps(done[name], indent=1) + "\n").encode())
    return done


def existing(out: Path) -> dict:
    """{run: breakdown} of the RUNS whose breakdown file exists (a partial run's report)."""
    return {n: json.loads(_file(out, n).read_text()) for n in RUNS if _file(out, n).is_file()}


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
            f"{a['visible in the frame']:.3f} for visibility alone."]


def report_lines(found: dict) -> list[str]:
    """The report's "Where the error comes from" section (none without breakdowns)."""
    from .evaluate.breakdown import format_breakdown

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
        lines += [f"**{name}**: " + format_breakdown(b), ""]
    return lines
