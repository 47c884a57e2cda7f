"""Shared benchmark helpers: the CPU model, median wall time of repeats, the environment
of a child process on the CPU, steady allocator settings, the scene benchmarks run in
(`bench_scene`) and the printed table (`table`)."""
from __future__ import annotations

import os
import platform
import re
import time

import numpy as np


def cpu_model() -> str:
    """The CPU's model name (/proc/cpuinfo on Linux, else `platform.processor()`), which
    every speed figure should be quoted beside: the same code runs at different speeds
    on different CPUs."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"


def cpu_child_env(devices: int | None = None) -> dict:
    """This environment for a child process on the CPU backend alone, with `devices` XLA
    host devices (None: no count, for a child that sets its own), the parent's other XLA
    flags kept."""
    flags = re.sub(r"--xla_force_host_platform_device_count=\d+", "",
                   os.environ.get("XLA_FLAGS", "")).strip()
    if devices is not None:
        flags = f"{flags} --xla_force_host_platform_device_count={devices}".strip()
    return dict(os.environ, JAX_PLATFORMS="cpu", XLA_FLAGS=flags)


def write_rows(path, rows: list[dict]) -> None:
    """Write a benchmark's rows with the CPU model as JSON ({"cpu", "rows"}), atomically:
    what a child of `crjax.bench.backends.run_on_cpu` hands back."""
    import json

    from crjax.atomic import atomic_write_bytes

    atomic_write_bytes(path, json.dumps({"cpu": cpu_model(), "rows": rows}).encode())


def median_time(fn, repeats: int) -> float:
    """Median wall-clock seconds of `repeats` calls of `fn()` (warm it up first)."""
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts))


def steady_malloc() -> bool:
    """Raise glibc's mmap/trim thresholds so large buffers are reused, not re-faulted
    (process-wide; helps every side of a benchmark alike). False where unavailable."""
    try:
        import ctypes

        libc = ctypes.CDLL("libc.so.6")
        # M_MMAP_THRESHOLD = -3, M_TRIM_THRESHOLD = -1
        return bool(libc.mallopt(-3, 1 << 30)) and bool(libc.mallopt(-1, 1 << 31))
    except (OSError, AttributeError):
        return False


def _hand_made_rooms(seed: int, grid: tuple[int, int], cell: float):
    """A 4 x 4 grid of rooms with doorways and 40 random boxes of furniture."""
    from crjax.scene import make_scene

    h = np.zeros(grid)
    gy, gx = grid
    for r in range(1, 4):  # a 4 x 4 grid of rooms with doorways
        h[r * gy // 4, :] = h[:, r * gx // 4] = 2.6
        for c in range(4):
            y0, x0 = r * gy // 4, c * gx // 4 + gx // 8
            h[y0, x0 - 10:x0 + 10] = 0.0
            h[c * gy // 4 + gy // 8 - 10:c * gy // 4 + gy // 8 + 10, r * gx // 4] = 0.0
    rng = np.random.default_rng(seed)
    for _ in range(40):  # furniture
        y, x = rng.integers(10, gy - 30), rng.integers(10, gx - 30)
        h[y:y + rng.integers(4, 20), x:x + rng.integers(4, 20)] = rng.uniform(0.3, 2.0)
    return make_scene(h, cell=cell)


def bench_scene(seed: int = 0, grid: tuple[int, int] = (256, 256), cell: float = 0.05):
    """(scene, description) of a benchmark: the procedural home `seed` on `grid` if
    `crjax.scene.procedural` is available, else hand-made rooms."""
    try:
        from crjax.scene.procedural import procedural_scene

        return procedural_scene(seed, grid=grid, cell=cell), f"procedural home seed {seed} {grid}"
    except ImportError:
        return _hand_made_rooms(seed, grid, cell), f"hand-made rooms {grid}"


def table(rows: list[dict], cols: list[str] | None = None) -> str:
    """rows as a right-aligned text table of the columns `cols` (default: every key of
    the rows, in order of appearance); missing cells are blank."""
    if cols is None:
        cols = list(dict.fromkeys(k for r in rows for k in r))

    def fmt(v):
        if isinstance(v, float):
            return f"{v:,.3g}" if abs(v) < 1000 else f"{v:,.0f}"
        return str(v)

    cells = [[fmt(r.get(c, "")) for c in cols] for r in rows]
    w = [max(len(c), *(len(x[i]) for x in cells)) for i, c in enumerate(cols)]
    line = lambda xs: "  ".join(x.rjust(n) for x, n in zip(xs, w, strict=True))  # noqa: E731
    return "\n".join([line(cols), line(["-" * n for n in w])] + [line(x) for x in cells])
