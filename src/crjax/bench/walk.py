"""Agent steps per second of `crjax.sim.walk.rollout` (no rendering) beside a NumPy reference.

    python -m crjax.bench.walk [--host-devices N] [--steps T] [--walks 1 1024 16384]

`bench_walk()` returns rows {walks, steps, devices, crjax_steps_per_s, numpy_steps_per_s,
ratio}. Both sides do the same walk in the same scene, measured in the same run:

- crjax: `walk.rollout` (jitted, warm, `block_until_ready`, median of `repeats`), random
  walk policy, 'ans' actuation noise, swept collision test, dead reckoning; the full
  `Trajectory` (poses, estimates, actions, bumps) is produced.
- numpy (`numpy_walks`): a straightforward float64 NumPy version of the same step,
  vectorised over walks with a Python loop over steps: the same policy, the same ANS
  mixture sampling (numpy's Generator draws the component uniform and three normals),
  the same collision sweep (`samples` points and `bisections` halvings, the same
  four-vertex clearance bound on the same `obstacle_dist` lattice, rounded to the byte
  codes of `dynamics.pack_clearance`, which packs them once before the loop), the same
  records.

Walks split over the JAX devices that exist when JAX starts: `--host-devices N` sets
`XLA_FLAGS=--xla_force_host_platform_device_count=N` before importing JAX (the caller can
set that variable instead). Each row reports the device count. Figures are medians; the
machine may be shared, so compare ratios taken in one run.
"""
from __future__ import annotations

import argparse
import os
import sys

import numpy as np

from crjax.bench.util import median_time, steady_malloc

_CACHE_DIR = os.path.join(".cache", "jax")
DEFAULT_STEPS = {1: 2000, 1024: 500, 16384: 200}


# ----------------------------------------------------------------- NumPy reference
def _wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def _compose(pose, m):
    c, s = np.cos(pose[:, 2]), np.sin(pose[:, 2])
    return np.stack([pose[:, 0] + c * m[:, 0] - s * m[:, 1], pose[:, 1] + s * m[:, 0] + c * m[:, 1],
                     _wrap(pose[:, 2] + m[:, 2])], 1)


def _packed_free(code, levels, origin, half, x, y):
    """`dynamics.is_free` at points (x, y): some corner v of the lattice square has code
    s >= 1 and (s - 1) u >= |p - v|, u = sqrt(2) half / levels; False off the grid.
    code: (na, nb) the byte code of every lattice vertex (`dynamics.pack_clearance`)."""
    na, nb = code.shape
    a = (y - origin[1]) / half
    b = (x - origin[0]) / half
    a0 = np.clip(np.floor(a), 0, na - 2).astype(np.intp)
    b0 = np.clip(np.floor(b), 0, nb - 2).astype(np.intp)
    fa, fb = a - a0, b - b0
    free = np.zeros(x.shape, bool)
    for da in (0, 1):
        for db in (0, 1):
            s = code[a0 + da, b0 + db]
            free |= (s >= 1) & ((s - 1) ** 2 * (2.0 / levels ** 2) >= (fa - da) ** 2 + (fb - db) ** 2)
    inside = (a >= 0) & (a <= na - 1) & (b >= 0) & (b <= nb - 1)
    return free & inside


def numpy_walks(scene, config, starts: np.ndarray, uniforms: np.ndarray | None = None,
                rng: np.random.Generator | None = None) -> dict:
    """The crjax walk in NumPy (float64), vectorised over walks, a loop over steps.

    scene: a `Scene` (its obstacle_dist, origin, cell are used). config: `WalkConfig`
    with the 'random' / 'rotation_heavy' / 'laser' policy, noise 'ans' or 'none' and
    'commanded' odometry. starts (N, 3). uniforms: optional (N, T) policy uniforms
    (default drawn from `rng`). Returns {'pose', 'est_pose': (N, T, 3), 'action',
    'collided': (N, T), 'final_pose', 'final_est_pose': (N, 3)}.
    """
    from crjax.sim.dynamics import CLEARANCE_LEVELS, POLICY_PROBS, pack_clearance, step_spec
    from crjax.sim.noise import ans_actuation, commanded_motion

    agent = config.agent
    if agent.noise not in ("ans", "none") or agent.odometry != "commanded":
        raise ValueError("numpy_walks: noise 'ans' or 'none' with 'commanded' odometry only")
    rng = np.random.default_rng(0) if rng is None else rng
    origin = np.asarray(scene.origin, np.float64)
    half = float(scene.cell) / 2
    # the lattice's codes as crjax packs them (setup, not timed per step): the low byte of
    # each vertex's word is its own corner's code
    code = np.asarray(pack_clearance(scene.obstacle_dist, scene.cell * 0.5, agent.radius)) & 0xFF
    spec = step_spec(config)
    n_s, n_b = spec.samples, spec.bisections
    probs = np.asarray(POLICY_PROBS.get(config.policy) or config.probs, np.float32)
    cum = np.cumsum(probs)
    cmd = commanded_motion(agent)
    if agent.noise == "ans":
        w, mu, cov = ans_actuation(agent)
        chol = np.zeros_like(cov)
        for a in range(4):
            for k in range(w.shape[1]):
                if w[a, k] > 0:
                    chol[a, k] = np.linalg.cholesky(cov[a, k])
        cw = np.cumsum(w, axis=1)[:, :-1]
    pose = np.array(starts, np.float64).reshape(-1, 3)
    n = len(pose)
    steps = config.steps
    est = pose.copy()
    collided = np.zeros(n, bool)
    rec_pose = np.empty((n, steps, 3))
    rec_est = np.empty((n, steps, 3))
    rec_action = np.empty((n, steps), np.int32)
    rec_coll = np.empty((n, steps), bool)
    for t in range(steps):
        rec_pose[:, t] = pose
        rec_est[:, t] = est
        u = rng.random(n) if uniforms is None else uniforms[:, t]
        action = np.where(collided, 3, (u >= cum[0]).astype(np.int32) + (u >= cum[1]))
        if agent.noise == "ans":
            k = (rng.random(n)[:, None] >= cw[action]).sum(1)
            z = rng.standard_normal((n, 3))
            motion = mu[action, k] + np.einsum("nij,nj->ni", chol[action, k], z)
        else:
            motion = cmd[action]
        target = _compose(pose, motion)
        delta = target[:, :2] - pose[:, :2]
        run = np.ones(n, bool)
        count = np.zeros(n, np.int32)
        for i in range(1, n_s + 1):
            p = pose[:, :2] + (i / n_s) * delta
            run &= _packed_free(code, CLEARANCE_LEVELS, origin, half, p[:, 0], p[:, 1])
            count += run
        clipped = count < n_s
        lo = count / n_s
        hi = lo + 1.0 / n_s
        for _ in range(n_b):
            mid = 0.5 * (lo + hi)
            p = pose[:, :2] + mid[:, None] * delta
            ok = _packed_free(code, CLEARANCE_LEVELS, origin, half, p[:, 0], p[:, 1])
            lo, hi = np.where(ok, mid, lo), np.where(ok, hi, mid)
        f = np.where(clipped, lo, 1.0)
        new = np.concatenate([pose[:, :2] + f[:, None] * delta, target[:, 2:]], 1)
        collided = clipped & (action == 0)
        reading = np.where(collided[:, None], cmd[action] * [0.0, 0.0, 1.0], cmd[action])
        est = _compose(est, reading)
        pose = new
        rec_action[:, t] = action
        rec_coll[:, t] = collided
    return {"pose": rec_pose, "est_pose": rec_est, "action": rec_action, "collided": rec_coll,
            "final_pose": pose, "final_est_pose": est}


# ------------------------------------------------------------------------ benchmark
def bench_scene(seed: int = 0, grid: tuple[int, int] = (256, 256)):
    """A procedural home (`crjax.scene.procedural`) if available, else hand-made rooms."""
    try:
        from crjax.scene.procedural import procedural_scene

        return procedural_scene(seed, grid=grid), f"procedural home seed {seed} {grid}"
    except ImportError:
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
        return make_scene(h), f"hand-made rooms {grid}"


def bench_walk(walks=(1, 1024, 16384), steps: int | dict | None = None, seed: int = 0, *,
               repeats: int = 3, numpy_repeats: int = 3, numpy_steps: int | None = None,
               scene=None, noise: str = "ans", steady: bool = True, verbose: bool = False) -> list[dict]:
    """Agent steps per second of `walk.rollout` and of `numpy_walks` for each batch size.

    walks: batch sizes (walks in one scene). steps: steps per walk (an int, a
    {walks: steps} dict, or None for `DEFAULT_STEPS`). numpy_steps: cap on the NumPy
    side's steps (its per-step cost does not depend on the walk length; default: the
    same steps). repeats: timed runs after a warm-up (median, >= 3 recommended).
    steady: keep freed memory in glibc (`benchutil.steady_malloc`) so that neither
    side pays page faults for fresh large output buffers on every call.
    Returns rows {walks, steps, devices, crjax_steps_per_s, numpy_steps_per_s, ratio}.
    """
    if steady:
        steady_malloc()
    import jax

    if not jax.config.jax_compilation_cache_dir:
        jax.config.update("jax_compilation_cache_dir", _CACHE_DIR)
    from crjax.sim import walk
    from crjax.config import AgentConfig, WalkConfig

    if scene is None:
        scene, _ = bench_scene(seed)
    reach_iy, reach_ix = np.nonzero(np.asarray(scene.reachable))
    rows = []
    for n in walks:
        if steps is None:
            t = DEFAULT_STEPS.get(n, 200)
        elif isinstance(steps, dict):
            t = int(steps.get(n, DEFAULT_STEPS.get(n, 200)))
        else:
            t = int(steps)
        cfg = WalkConfig(steps=t, walks_per_scene=int(n), agent=AgentConfig(noise=noise))
        key = jax.random.key(seed)
        run = lambda: jax.block_until_ready(walk.rollout(key, scene, cfg))  # noqa: E731
        run()  # compile / warm up
        t_jax = median_time(run, repeats)
        tn = t if numpy_steps is None else min(t, int(numpy_steps))
        ncfg = WalkConfig(steps=tn, walks_per_scene=int(n), agent=AgentConfig(noise=noise))
        rng = np.random.default_rng(seed)
        sel = rng.integers(0, len(reach_iy), n)
        c, o = float(scene.cell), np.asarray(scene.origin, np.float64)
        starts = np.stack([o[0] + (reach_ix[sel] + 0.5) * c, o[1] + (reach_iy[sel] + 0.5) * c,
                           rng.uniform(-np.pi, np.pi, n)], 1)
        t_np = median_time(lambda: numpy_walks(scene, ncfg, starts, rng=rng), numpy_repeats)
        row = {"walks": int(n), "steps": t, "devices": len(jax.local_devices()),
               "crjax_steps_per_s": n * t / t_jax, "numpy_steps_per_s": n * tn / t_np}
        row["ratio"] = row["crjax_steps_per_s"] / row["numpy_steps_per_s"]
        rows.append(row)
        if verbose:
            print(row, flush=True)
    return rows


def _table(rows: list[dict]) -> str:
    cols = list(rows[0].keys())

    def fmt(v):
        if isinstance(v, float):
            return f"{v:,.3g}" if abs(v) < 1000 else f"{v:,.0f}"
        return str(v)

    cells = [[fmt(r[c]) for c in cols] for r in rows]
    w = [max(len(c), *(len(x[i]) for x in cells)) for i, c in enumerate(cols)]
    line = lambda xs: "  ".join(x.rjust(k) for x, k in zip(xs, w))  # noqa: E731
    return "\n".join([line(cols), line(["-" * k for k in w])] + [line(x) for x in cells])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m crjax.bench.walk", description=__doc__.splitlines()[0])
    ap.add_argument("--host-devices", type=int, default=0,
                    help="split the CPU into N XLA host devices (sets XLA_FLAGS before JAX starts)")
    ap.add_argument("--walks", type=int, nargs="+", default=[1, 1024, 16384])
    ap.add_argument("--steps", type=int, default=None, help="steps per walk (default per batch size)")
    ap.add_argument("--numpy-steps", type=int, default=None, help="cap on the NumPy side's steps")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-steady-malloc", action="store_true")
    args = ap.parse_args(argv)
    if args.host_devices:
        if "jax" in sys.modules:
            raise SystemExit("--host-devices must be set before JAX is imported")
        os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") +
                                   f" --xla_force_host_platform_device_count={args.host_devices}")
    import jax

    jax.config.update("jax_compilation_cache_dir", _CACHE_DIR)
    scene, desc = bench_scene(args.seed)
    print(f"agent steps per second without rendering, {desc}, {len(jax.local_devices())} JAX "
          f"device(s), {os.cpu_count()} CPUs; medians of {args.repeats} runs", flush=True)
    rows = bench_walk(walks=tuple(args.walks), steps=args.steps, seed=args.seed, repeats=args.repeats,
                      numpy_steps=args.numpy_steps, scene=scene, steady=not args.no_steady_malloc)
    print(_table(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
