"""`crjax.bench.backends`: an accelerator's rows against the same machine's CPU, measured
by a child process on the CPU backend."""
import os

import pytest

from crjax.bench import backends


def test_cpu_env_runs_a_child_on_the_cpu_with_one_device_per_core(monkeypatch):
    monkeypatch.setenv("XLA_FLAGS", "--xla_cpu_foo=1 --xla_force_host_platform_device_count=7")
    env = backends.cpu_env(3)
    assert env["JAX_PLATFORMS"] == "cpu"
    assert env["XLA_FLAGS"] == "--xla_cpu_foo=1 --xla_force_host_platform_device_count=3"
    assert backends.cpu_env()["XLA_FLAGS"].endswith(f"count={os.cpu_count()}")
    from crjax.bench.util import cpu_child_env  # a child that sets its own count

    assert cpu_child_env()["XLA_FLAGS"] == "--xla_cpu_foo=1"
    assert cpu_child_env()["JAX_PLATFORMS"] == "cpu"


def test_ratios_are_this_backends_default_form_over_the_cpus():
    here = [{"walks": 1024, "steps": 500, "form": "plain", "crjax_steps_per_s": 8e8},
            {"walks": 1024, "steps": 500, "form": "cpu", "crjax_steps_per_s": 2e8,
             "vs_first_form": 0.25, "same_walks": True},
            {"walks": 262144, "steps": 200, "form": "plain", "crjax_steps_per_s": 3e9}]
    cpu = [{"walks": 1024, "steps": 500, "devices": 16, "crjax_steps_per_s": 4e7},
           {"walks": 262144, "steps": 200, "devices": 16, "crjax_steps_per_s": 5e7},
           {"walks": 7, "steps": 1, "devices": 16, "crjax_steps_per_s": 1.0}]
    rows = backends.walk_against_cpu(here, cpu)
    assert [(r["walks"], r["form"], r["ratio"]) for r in rows] == [(1024, "plain", 20.0),
                                                                  (262144, "plain", 60.0)]
    render = backends.render_against_cpu(
        [{"resolution": "64x64", "crjax_fps": 9000.0}, {"resolution": "32x32", "crjax_fps": 1.0}],
        [{"resolution": "64x64", "crjax_fps": 1000.0, "devices": 16},
         {"resolution": "256x256", "crjax_fps": 50.0, "devices": 16}])
    assert render == [{"resolution": "64x64", "fps": 9000.0, "cpu_fps": 1000.0,
                       "cpu_devices": 16, "ratio": 9.0}]
    lines = backends.goal_lines(rows, render)
    assert lines == ["walk, 262144 walks: 60x the CPU (goal 50x: met)",
                     "render 64x64: 9x the CPU (goal 10x: NOT met)"]
    assert backends.goal_lines([], [])[-1] == "render 64x64: not measured"


def test_a_child_on_the_cpu_reports_its_rows_and_a_failing_one_says_why():
    got = backends.run_on_cpu("walk", ["--walks", "8", "--steps", "10", "--repeats", "1"],
                              timeout=300)
    (row,) = got["rows"]
    assert got["cpu"] and row["walks"] == 8 and row["form"] == "cpu"
    assert row["crjax_steps_per_s"] > 0
    with pytest.raises(RuntimeError, match="on the CPU failed"):
        backends.run_on_cpu("walk", ["--walks", "not-a-number"], timeout=300)


def test_the_suite_runs_the_chosen_sections_and_compares_them_with_the_cpu(monkeypatch, tmp_path):
    """`python -m crjax.bench --sections walk render --against-cpu`: only those sections,
    then each measured again by a CPU child, the ratios and goal lines in the JSON."""
    import json

    from crjax.bench import render, suite, walk

    asked = []

    def fake_walk(walks, forms, numpy_steps):
        asked.append(("walk", walks, forms))
        return [{"walks": n, "steps": 5, "form": f, "crjax_steps_per_s": 100.0 * n,
                 **({"vs_first_form": 0.5} if f != forms[0] else {})}
                for n in walks for f in forms]

    def fake_child(module, args, timeout=None):
        asked.append((module, args))
        if module == "walk":
            return {"rows": [{"walks": 1024, "steps": 5, "devices": 2,
                              "crjax_steps_per_s": 1024.0}]}
        return {"rows": [{"resolution": "64x64", "crjax_fps": 10.0, "devices": 2}]}

    monkeypatch.setattr(walk, "bench_walk", fake_walk)
    monkeypatch.setattr(render, "bench_render",
                        lambda: [{"resolution": "64x64", "crjax_fps": 200.0}])
    monkeypatch.setattr(backends, "run_on_cpu", fake_child)
    out = tmp_path / "bench.json"
    import jax

    cache = jax.config.jax_compilation_cache_dir
    try:
        assert suite.main(["--sections", "walk", "render", "--against-cpu", "--quick",
                           "--out", str(out)]) == 0
    finally:  # the suite sets its own compilation cache
        jax.config.update("jax_compilation_cache_dir", cache)
    got = json.loads(out.read_text())
    assert asked[0] == ("walk", (1, 1024), ("cpu", "plain"))
    assert asked[1] == ("walk", ["--walks", "1", "1024", "--forms", "cpu", "--repeats", "3",
                                 "--no-reference"])
    assert asked[2][0] == "render" and "--no-embree" in asked[2][1]
    assert set(got) == {"machine", "walk", "render", "walk_vs_cpu", "render_vs_cpu", "goals_vs_cpu"}
    assert got["walk_vs_cpu"] == [{"walks": 1024, "steps": 5, "form": "cpu",
                                   "steps_per_s": 102400.0, "cpu_steps_per_s": 1024.0,
                                   "cpu_devices": 2, "ratio": 100.0}]
    assert got["goals_vs_cpu"] == ["walk, 1024 walks: 100x the CPU (goal 50x: met)",
                                   "render 64x64: 20x the CPU (goal 10x: met)"]
