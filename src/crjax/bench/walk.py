"""Agent steps per second of `crjax.sim.walk.rollout` (no rendering) beside a NumPy reference.

    python -m crjax.bench.walk [--host-devices N] [--steps T] [--walks 1 1024 16384]
                               [--forms cpu plain] [--out rows.json]

`bench_walk()` returns rows {walks, steps, devices, form, crjax_steps_per_s,
numpy_steps_per_s, ratio}. Both sides do the same kind of walk in the same scene,
measured in the same run:

- crjax: `walk.rollout` (jitted, warm, `block_until_ready`, median of `repeats`), random
  walk policy, 'ans' actuation noise, swept collision test, dead reckoning; the full
  `Trajectory` (poses, estimates, actions, bumps) is produced.
- numpy: the independent reference walk of the repository's tests/reference_walk.py
  (`reference_walks`: float64 NumPy, vectorised over walks with a Python loop over
  steps; the same policy and noise model, its own sampling of the JSON mixtures, exact
  point-to-square collision geometry with closed-form first contacts, the same records).
  It is loaded by file path from the source tree; where that file is absent (an
  installed package), the rows hold the crjax figures alone and a note says so.

`--forms cpu plain` times both forms of the walk step (`crjax.sim.dynamics.WALK_FORMS`:
the CPU's fusion barriers and select chains, and the plain program), each beside the
first, and checks that they walk the same walks bit for bit.

Walks split over the JAX devices that exist when JAX starts: `--host-devices N` sets
`XLA_FLAGS=--xla_force_host_platform_device_count=N` before importing JAX (the caller can
set that variable instead). Each row reports the device count. Figures are medians; the
machine may be shared, so compare ratios taken in one run.
"""
from __future__ import annotations

import argparse
import importlib.util
import os
import sys
from pathlib import Path

import numpy as np

from crjax.bench.util import bench_scene, cpu_model, median_time, steady_malloc, table, write_rows
from crjax.config import AgentConfig, WalkConfig

_CACHE_DIR = os.path.join(".cache", "jax")
DEFAULT_STEPS = {1: 2000, 1024: 500, 16384: 200}
REFERENCE_FILE = Path(__file__).resolve().parents[3] / "tests" / "reference_walk.py"


def load_reference(path: Path | str | None = None):
    """The reference walk module (tests/reference_walk.py of the source tree) loaded by
    file path, or None where the file is absent."""
    path = Path(path or REFERENCE_FILE)
    if not path.is_file():
        return None
    spec = importlib.util.spec_from_file_location("crjax_bench_reference_walk", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


# ------------------------------------------------------------------------ benchmark
def bench_walk(walks=(1, 1024, 16384), steps: int | dict | None = None, seed: int = 0, *,
               repeats: int = 3, numpy_repeats: int = 3, numpy_steps: int | None = None,
               scene=None, noise: str = "ans", steady: bool = True, verbose: bool = False,
               reference="default", forms=None) -> list[dict]:
    """Agent steps per second of `walk.rollout` and of the NumPy reference walk
    (tests/reference_walk.py) for each batch size.

    walks: batch sizes (walks in one scene). steps: steps per walk (an int, a
    {walks: steps} dict, or None for `DEFAULT_STEPS`). numpy_steps: cap on the NumPy
    side's steps (its per-step cost does not depend on the walk length; default: the
    same steps). repeats: timed runs after a warm-up (median, >= 3 recommended).
    steady: keep freed memory in glibc (`crjax.bench.util.steady_malloc`) so that neither
    side pays page faults for fresh large output buffers on every call.
    reference: the reference module, a path to it, or None for none ('default':
    `load_reference()`); without one (or for a noise model it does not have, 'pyrobot')
    the rows hold the crjax figures alone and a note is printed.
    forms: the walk step's forms to time (`crjax.sim.dynamics.WALK_FORMS`; default: the
    local devices' `default_form()` alone), one row each per batch size; the rows of
    the second and later forms hold their speed over the first form's (`vs_first_form`)
    and whether their walks are the first form's bit for bit (`same_walks`).
    Returns rows {walks, steps, devices, form, crjax_steps_per_s, numpy_steps_per_s,
    ratio} (no numpy_steps_per_s and ratio without the reference).
    """
    if steady:
        steady_malloc()
    import jax

    if not jax.config.jax_compilation_cache_dir:
        jax.config.update("jax_compilation_cache_dir", _CACHE_DIR)
    from crjax.sim.dynamics import default_form

    forms = (default_form(),) if forms is None else tuple(forms)
    reference = _resolve_reference(reference, noise)
    if scene is None:
        scene, _ = bench_scene(seed)
    ref_inputs = None if reference is None else _reference_inputs(reference, scene)
    rows = []
    for n in walks:
        t = _steps_for(int(n), steps)
        cfg = WalkConfig(steps=t, walks_per_scene=int(n), agent=AgentConfig(noise=noise))
        numpy_rate = None
        if reference is not None:
            tn = t if numpy_steps is None else min(t, int(numpy_steps))
            numpy_rate = n * tn / median_time(
                _reference_run(reference, ref_inputs, cfg, tn, seed), numpy_repeats)
        rows += _form_rows(jax.random.key(seed), scene, cfg, forms, repeats, numpy_rate)
        if verbose:
            print(rows[-len(forms):], flush=True)
    return rows


def _form_rows(key, scene, cfg, forms, repeats: int, numpy_rate: float | None) -> list[dict]:
    """One row per walk form of `cfg`'s walks timed (warm, median of `repeats`), beside
    the NumPy reference's steps/s `numpy_rate` (None: none)."""
    import jax

    from crjax.sim import walk

    n, t = cfg.walks_per_scene, cfg.steps
    rows, first = [], None
    for form in forms:
        run = lambda: jax.block_until_ready(walk.rollout(key, scene, cfg, form=form))  # noqa: E731, B023 (timed in this iteration)
        out = run()  # compile / warm up
        row = {"walks": n, "steps": t, "devices": len(jax.local_devices()), "form": form,
               "crjax_steps_per_s": n * t / median_time(run, repeats)}
        if numpy_rate is not None:
            row["numpy_steps_per_s"] = numpy_rate
            row["ratio"] = row["crjax_steps_per_s"] / numpy_rate
        if first is None:
            first = (out, row["crjax_steps_per_s"])
        else:
            row["vs_first_form"] = row["crjax_steps_per_s"] / first[1]
            row["same_walks"] = all(np.asarray(a).tobytes() == np.asarray(b).tobytes()
                                    for a, b in zip(jax.tree.leaves(first[0]),
                                                    jax.tree.leaves(out), strict=True))
        rows.append(row)
        del out
    return rows


def _steps_for(n: int, steps) -> int:
    if steps is None:
        return DEFAULT_STEPS.get(n, 200)
    if isinstance(steps, dict):
        return int(steps.get(n, DEFAULT_STEPS.get(n, 200)))
    return int(steps)


def _resolve_reference(reference, noise: str):
    """The reference module to time against, or None (with a note saying why)."""
    if reference is None:
        print("(no NumPy reference walk asked for: crjax figures alone)", flush=True)
        return None
    if isinstance(reference, (str, Path)):
        path = REFERENCE_FILE if reference == "default" else Path(reference)
        reference = load_reference(path)
        if reference is None:
            print(f"(the NumPy reference walk {path} is not in this installation: crjax "
                  "figures alone)", flush=True)
            return None
    if noise not in ("ans", "none"):
        print(f"(the NumPy reference walk has no {noise!r} noise model: crjax figures alone)",
              flush=True)
        return None
    return reference


def _reference_inputs(reference, scene) -> dict:
    """What every reference call on `scene` shares: its plain arrays, the noise models
    and its reachable cells, read once per benchmark."""
    reach_iy, reach_ix = np.nonzero(np.asarray(scene.reachable))
    return {"arrays": reference.scene_arrays(scene), "noise": reference.load_noise(),
            "reach": (reach_iy, reach_ix)}


def _reference_run(reference, inputs: dict, cfg, steps: int, seed: int):
    """A call of the reference walk: cfg.walks_per_scene walks of `steps` steps from
    random reachable cells of the scene of `inputs` (`_reference_inputs`), with cfg's
    agent and policy."""
    arrays, noise_data = inputs["arrays"], inputs["noise"]
    reach_iy, reach_ix = inputs["reach"]
    n = cfg.walks_per_scene
    rng = np.random.default_rng(seed)
    sel = rng.integers(0, len(reach_iy), n)
    c, o = arrays["cell"], arrays["origin"]
    starts = np.stack([o[0] + (reach_ix[sel] + 0.5) * c, o[1] + (reach_iy[sel] + 0.5) * c,
                       rng.uniform(-np.pi, np.pi, n)], 1)
    a = cfg.agent

    def run():
        return reference.reference_walks(
            arrays["height"], arrays["cell"], arrays["origin"], starts, steps,
            floor_clearance=arrays["floor_clearance"], radius=a.radius,
            forward_m=a.forward_m, turn_deg=a.turn_deg, around_deg=a.around_deg,
            probs=cfg.probs, noise=a.noise, rng=rng, noise_data=noise_data)

    return run


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m crjax.bench.walk",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("--host-devices", type=int, default=0,
                    help="split the CPU into N XLA host devices (sets XLA_FLAGS before JAX starts)")
    ap.add_argument("--walks", type=int, nargs="+", default=[1, 1024, 16384])
    ap.add_argument("--steps", type=int, default=None,
                    help="steps per walk (default per batch size)")
    ap.add_argument("--numpy-steps", type=int, default=None, help="cap on the NumPy side's steps")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-steady-malloc", action="store_true")
    ap.add_argument("--forms", nargs="+", default=None, metavar="FORM",
                    help="walk forms to time, of cpu, plain (default: this backend's own)")
    ap.add_argument("--out", default=None, help="also write the rows here as JSON (atomically)")
    ap.add_argument("--no-reference", action="store_true",
                    help="crjax's figures alone, without the NumPy reference walk")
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
          f"device(s), {os.cpu_count()} CPUs ({cpu_model()}); medians of {args.repeats} runs",
          flush=True)
    rows = bench_walk(walks=tuple(args.walks), steps=args.steps, seed=args.seed,
                      repeats=args.repeats, numpy_steps=args.numpy_steps, scene=scene,
                      steady=not args.no_steady_malloc, forms=args.forms,
                      reference=None if args.no_reference else "default")
    print(table(rows))
    if args.out:
        write_rows(args.out, rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
