"""`crjax.bench.walk`: its figures are the measured work over the measured times, its NumPy
side is tests/reference_walk.py (crjax's walks are checked against that reference in
tests/test_reference_walk.py), and it reports crjax alone where the reference is absent."""
import types

import jax
import numpy as np
import pytest

import reference_walk as R
from crjax.bench import util as bench_util
from crjax.bench import walk as bench
from crjax.scene import make_scene
from crjax.sim import walk
from helpers import room_scene_arrays


@pytest.fixture(scope="module")
def room():
    return make_scene(room_scene_arrays(), cell=0.05)


def test_bench_rows_are_the_measured_work_over_the_measured_times(room, monkeypatch):
    """The bench's clock is replaced by a virtual one that only the two sides' calls move:
    each call of `walk.rollout` or of the reference's `reference_walks` (which also
    records the walks and steps it was asked for) does its real work, then advances the
    clock by a duration set here, different for every call and not evenly spaced (so a
    mean would not pass for the median). Each row's steps/s must then
    be walks x steps over the median of its own timed calls' durations, exactly (the
    first crjax call of a row warms up and is not timed), the NumPy side's steps capped by
    numpy_steps, and its ratio the ratio of the two."""
    clock = [100.0]
    durations = {"crjax": [], "numpy": []}
    asked = []
    real_rollout = walk.rollout

    def advance(side):
        d = {"crjax": 0.001, "numpy": 0.01}[side] * (1 + 7 * len(durations[side]) % 11)
        durations[side].append(d)
        clock[0] += d

    def timed_rollout(*a, **kw):
        out = jax.block_until_ready(real_rollout(*a, **kw))
        advance("crjax")
        return out

    def timed_reference(height, cell, origin, starts, steps, **kw):
        asked.append((len(starts), steps, kw["noise"], np.asarray(height).shape))
        out = R.reference_walks(height, cell, origin, starts, steps, **kw)
        assert out["pose"].shape == (len(starts), steps, 3)
        advance("numpy")
        return out

    ref = types.SimpleNamespace(reference_walks=timed_reference, scene_arrays=R.scene_arrays,
                                load_noise=R.load_noise)
    monkeypatch.setattr(walk, "rollout", timed_rollout)
    monkeypatch.setattr(bench_util, "time", types.SimpleNamespace(perf_counter=lambda: clock[0]))
    rows = bench.bench_walk(walks=(1, 8), steps=20, repeats=3, numpy_repeats=3, numpy_steps=12,
                            scene=room, reference=ref)
    assert [r["walks"] for r in rows] == [1, 8] and all(r["steps"] == 20 for r in rows)
    assert asked == [(1, 12, "ans", (64, 64))] * 3 + [(8, 12, "ans", (64, 64))] * 3
    assert len(durations["crjax"]) == 8 and len(set(durations["crjax"])) == 8
    for i, r in enumerate(rows):
        t_c = np.median(durations["crjax"][4 * i + 1:4 * i + 4])  # the first call warms up
        t_n = np.median(durations["numpy"][3 * i:3 * i + 3])
        assert r["crjax_steps_per_s"] == pytest.approx(r["walks"] * 20 / t_c, rel=1e-9)
        assert r["numpy_steps_per_s"] == pytest.approx(r["walks"] * 12 / t_n, rel=1e-9)
        assert r["ratio"] == pytest.approx((20 / t_c) / (12 / t_n), rel=1e-9)


def test_bench_cli_prints_the_table_and_without_the_reference_crjax_alone(room, monkeypatch,
                                                                           capsys):
    monkeypatch.setattr(bench, "bench_scene", lambda seed=0: (room, "the test room"))
    assert bench.main(["--walks", "1", "8", "--steps", "20", "--repeats", "1"]) == 0
    out = capsys.readouterr().out
    lines = out.splitlines()
    head = lines.index(next(x for x in lines if x.split()[:1] == ["walks"]))
    cols = lines[head].split()
    assert cols == ["walks", "steps", "devices", "form", "crjax_steps_per_s", "numpy_steps_per_s",
                    "ratio"]
    for line in lines[head + 2:head + 4]:
        v = dict(zip(cols, line.split(), strict=True))
        ratio = (float(v["crjax_steps_per_s"].replace(",", ""))
                 / float(v["numpy_steps_per_s"].replace(",", "")))
        assert float(v["ratio"]) == pytest.approx(ratio, rel=0.01)  # 3 significant digits printed
    assert "the test room" in out and "not in this installation" not in out
    # an installation without tests/: the crjax figures alone, and a note
    monkeypatch.setattr(bench, "REFERENCE_FILE",
                        bench.REFERENCE_FILE.parent / "no_such_reference.py")
    assert bench.load_reference() is None
    assert bench.main(["--walks", "1", "8", "--steps", "20", "--repeats", "1"]) == 0
    out = capsys.readouterr().out
    assert "no_such_reference.py is not in this installation: crjax figures alone" in out
    cols = next(x for x in out.splitlines() if x.split()[:1] == ["walks"]).split()
    assert cols == ["walks", "steps", "devices", "form", "crjax_steps_per_s"]


def test_both_forms_are_timed_and_compared_with_the_first(room, monkeypatch, tmp_path):
    """`--forms cpu plain`: a row per form, the second beside the first (its speed over
    the first's, and whether it walked the same walks bit for bit), written as JSON."""
    import json

    monkeypatch.setattr(bench, "bench_scene", lambda seed=0: (room, "the test room"))
    out = tmp_path / "walk.json"
    assert bench.main(["--walks", "8", "--steps", "20", "--repeats", "1", "--forms", "cpu",
                       "plain", "--out", str(out)]) == 0
    got = json.loads(out.read_text())
    rows = got["rows"]
    assert got["cpu"] and [r["form"] for r in rows] == ["cpu", "plain"]
    assert "vs_first_form" not in rows[0]
    assert rows[1]["numpy_steps_per_s"] == rows[0]["numpy_steps_per_s"]
    assert rows[1]["vs_first_form"] == pytest.approx(rows[1]["crjax_steps_per_s"] /
                                                     rows[0]["crjax_steps_per_s"])
    assert isinstance(rows[1]["same_walks"], bool)


def test_the_bench_loads_the_repositorys_reference():
    mod = bench.load_reference()
    assert mod is not None and mod.__file__ == str(bench.REFERENCE_FILE)
    assert bench.REFERENCE_FILE.samefile(R.__file__)
    assert not hasattr(bench, "numpy_walks")


# ------------------------------------------------ building blocks of the fast rollout
def test_fast_path_building_blocks():
    import jax.numpy as jnp
    from jax.extend.random import threefry_2x32

    from crjax.sim import dynamics, noise

    # our fused Threefry-2x32 is the real one
    k = jnp.array([7, 99], jnp.uint32)
    c = jnp.arange(64, dtype=jnp.uint32)
    assert np.array_equal(np.asarray(threefry_2x32(k, c)),
                          np.concatenate([np.asarray(x) for x in
                                          noise.threefry2x32(k[0], k[1], c[:32], c[32:])]))
    # materialize is the identity (NaN, -0, ints, bools, vectors), also under vmap
    x = jnp.array([np.nan, -0.0, 1.5, -np.inf], jnp.float32)
    tree = (x, jnp.array([3, -7, 0, 2 ** 31 - 1], jnp.int32), jnp.array([True, False, True, False]),
            jnp.arange(12.0).reshape(4, 3))
    for out in (dynamics.materialize(tree), jax.jit(jax.vmap(dynamics.materialize))(tree)):
        for a, b in zip(tree, out, strict=True):
            assert np.asarray(a).tobytes() == np.asarray(b).tobytes()
    # vectorised sincos / wrap
    a = np.random.default_rng(0).uniform(-100, 100, 10000).astype(np.float32)
    s, co = jax.jit(dynamics.sincos)(a)
    assert np.abs(np.asarray(s) - np.sin(a.astype(np.float64))).max() < 3e-7
    assert np.abs(np.asarray(co) - np.cos(a.astype(np.float64))).max() < 3e-7
    w = np.asarray(jax.jit(dynamics.wrap_angle)(a))
    assert w.min() >= -np.pi - 1e-6 and w.max() < np.pi + 1e-6
    assert np.abs(np.sin(w) - np.sin(a)).max() < 1e-4
