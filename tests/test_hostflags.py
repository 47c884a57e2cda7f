"""XLA flags set before JAX starts (`crjax.hostflags`), in fresh interpreters."""
import os
import subprocess
import sys

from crjax.hostflags import YNN_OFF, _jaxlib_knows


def _run(code, **env):
    e = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    e.update(env)
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=e)
    assert r.returncode == 0, r.stderr
    return r.stdout.split("\n")


def test_flags_added_once_and_jax_starts_with_them():
    out = _run("from crjax.hostflags import set_xla_flags; print(set_xla_flags(2)); "
               "import jax; print(len(jax.devices()))")
    assert "--xla_force_host_platform_device_count=2" in out[0]
    assert (YNN_OFF in out[0]) == _jaxlib_knows(YNN_OFF)
    assert out[1] == "2"
    # explicit settings are kept; nothing changes once jax is imported
    out = _run("from crjax.hostflags import set_xla_flags; print(set_xla_flags(4))",
               XLA_FLAGS="--xla_force_host_platform_device_count=3")
    assert out[0].count("device_count") == 1 and "count=3" in out[0]
    out = _run("import jax; from crjax.hostflags import set_xla_flags; print(set_xla_flags(4))")
    assert out[0] == ""


def test_unknown_flag_is_not_known():
    assert not _jaxlib_knows("--xla_cpu_no_such_flag_at_all=1")
