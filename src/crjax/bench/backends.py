"""An accelerator against the same machine's CPU: the walk's steps/s and the renderer's
frames/s measured again on the CPU, in a child process of the same benchmark run
(`JAX_PLATFORMS=cpu`, one XLA host device per core), beside the accelerator's rows.

`make bench` does this by itself where JAX's default backend is not the CPU (goals: walks
at least 50x, rendering at 64 x 64 at least 10x the CPU); `python -m crjax.bench
--against-cpu` does it on a CPU too (a ratio near 1, the run checking itself).
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from crjax.bench.util import cpu_child_env

GOALS = {"walk": 50.0, "render": 10.0}
"""Goal ratios, accelerator over CPU: walk steps/s at the largest batch, and render
frames/s at 64 x 64."""


def cpu_env(cores: int | None = None) -> dict:
    """This environment for a child on the CPU backend alone, `cores` XLA host devices
    (default: one per core), the parent's other XLA flags kept."""
    return cpu_child_env(cores or os.cpu_count() or 1)


def run_on_cpu(module: str, args: list[str], *, timeout: float | None = None) -> dict:
    """Run `python -m crjax.bench.<module> <args> --out F` on the CPU backend and return
    what it wrote to F (its rows as JSON)."""
    with tempfile.TemporaryDirectory(prefix="crjax-bench-cpu-") as tmp:
        out = Path(tmp) / "rows.json"
        cmd = [sys.executable, "-m", f"crjax.bench.{module}", *args, "--out", str(out)]
        done = subprocess.run(cmd, env=cpu_env(), capture_output=True, text=True,
                              timeout=timeout)
        if done.returncode != 0 or not out.is_file():
            raise RuntimeError(f"{' '.join(cmd)} on the CPU failed (exit {done.returncode}):"
                               f"\n{done.stderr[-2000:]}")
        return json.loads(out.read_text())


def walk_against_cpu(rows: list[dict], cpu_rows: list[dict]) -> list[dict]:
    """Per batch size: this backend's steps/s (its own default form's row) over the CPU's
    (the CPU's default form, 'cpu')."""
    here = {r["walks"]: r for r in rows if r.get("vs_first_form") is None}
    out = []
    for c in cpu_rows:
        h = here.get(c["walks"])
        if h is None:
            continue
        out.append({"walks": c["walks"], "steps": c["steps"], "form": h["form"],
                    "steps_per_s": h["crjax_steps_per_s"],
                    "cpu_steps_per_s": c["crjax_steps_per_s"], "cpu_devices": c["devices"],
                    "ratio": h["crjax_steps_per_s"] / c["crjax_steps_per_s"]})
    return out


def render_against_cpu(rows: list[dict], cpu_rows: list[dict]) -> list[dict]:
    """Per resolution: this backend's frames/s over the CPU's (every device each)."""
    here = {r["resolution"]: r for r in rows}
    return [{"resolution": c["resolution"], "fps": here[c["resolution"]]["crjax_fps"],
             "cpu_fps": c["crjax_fps"], "cpu_devices": c["devices"],
             "ratio": here[c["resolution"]]["crjax_fps"] / c["crjax_fps"]}
            for c in cpu_rows if c["resolution"] in here]


def goal_lines(walk_rows: list[dict], render_rows: list[dict]) -> list[str]:
    """A line per goal: the measured ratio against the goal, or why there is none."""
    lines = []
    if walk_rows:
        big = max(walk_rows, key=lambda r: r["walks"])
        ok = "met" if big["ratio"] >= GOALS["walk"] else "NOT met"
        lines.append(f"walk, {big['walks']} walks: {big['ratio']:.3g}x the CPU "
                     f"(goal {GOALS['walk']:g}x: {ok})")
    r64 = [r for r in render_rows if r["resolution"] == "64x64"]
    if r64:
        ok = "met" if r64[0]["ratio"] >= GOALS["render"] else "NOT met"
        lines.append(f"render 64x64: {r64[0]['ratio']:.3g}x the CPU "
                     f"(goal {GOALS['render']:g}x: {ok})")
    else:
        lines.append("render 64x64: not measured")
    return lines
