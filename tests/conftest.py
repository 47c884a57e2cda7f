"""Test setup: a persistent JAX compilation cache (.cache/jax) so reruns, and tests that
compile the same programs in other xdist workers, reuse compiled code.

jaxlib 0.10.2 on the CPU has segfaulted in `executable.serialize()` while writing an
entry to this cache (in 2 of 3 cold full runs with two workers, each time compiling the
regression decoder of tests/test_predict.py, never when that test ran alone or in a
fresh worker). `make test` therefore reruns, once, only a test whose worker crashed
(pytest-rerunfailures, `--only-rerun "crashed while running"`); a test that fails is
never rerun.

The suite compiles far more than it runs (tiny shapes, many distinct programs): XLA's
backend optimisation level 0 and no expensive LLVM passes halve the compile time of a
tiny train step (10.4 -> 4.9 s on this project's 2-core Xeon) and cut a cold suite from
766 to 593 s (545-565 s once the tiny runs of several modules shared one train step).
XLA's older (non-MLIR) CPU fusion emitters halve it again (7.8-8.2 -> 3.7-4.0 s on the
2-core AMD EPYC, the step itself as fast) and cut a cold suite there from 998-1018 to 656-657 s;
and single-threaded Eigen kernels (each of the two workers on its own core, not
both spreading over both) cut it further to 603 s (user CPU 1230 -> 1087 s). Each
of these two flags is used only where this jaxlib knows it (an unknown XLA flag aborts
the process), asked once per jaxlib version of one child process (both flags together)
and remembered in .cache/.
Tests that compare two processes bitwise pass these flags on to the child (results may
differ in the last bit between optimisation levels, never between runs).

The suite starts many Python processes: the two workers, and the children of the
multi-process, crash, CLI and bench tests. Where PYTHONDONTWRITEBYTECODE is set (as on this
project's machines) none of them writes a .pyc, so each one compiled the sources of jax,
flax, scipy and the rest again: `import crjax.train` took 11.1 s instead of 5.3 s.
`make setup` byte-compiles .venv once (about 25 s on 2 cores)."""
import importlib.metadata
import json
import os
import subprocess
import sys

_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _starts_with(flags: str) -> bool:
    """Whether a child process starts JAX with XLA_FLAGS=`flags`."""
    env = dict(os.environ, XLA_FLAGS=flags, JAX_PLATFORMS="cpu")
    start = "import jax; jax.numpy.zeros(1).block_until_ready()"
    return subprocess.run([sys.executable, "-c", start], env=env, capture_output=True,
                          timeout=300).returncode == 0


def _xla_knows(flags: tuple[str, ...]) -> dict[str, bool]:
    """{flag: whether this jaxlib's XLA accepts it}: the flags not yet remembered are
    tried together in one child process, and one by one only if that fails."""
    f = os.path.join(_ROOT, ".cache", f"xla_flags-{importlib.metadata.version('jaxlib')}.json")
    known = {}
    if os.path.isfile(f):
        with open(f) as fh:
            known = json.load(fh)
    new = [flag for flag in flags if flag not in known]
    if new:
        together = _starts_with(" ".join(new))
        known.update({flag: together or _starts_with(flag) for flag in new})
        os.makedirs(os.path.dirname(f), exist_ok=True)
        tmp = f"{f}.{os.getpid()}"
        with open(tmp, "w") as fh:
            json.dump(known, fh)
        os.replace(tmp, f)  # concurrent workers write the same answer
    return {flag: known[flag] for flag in flags}


os.environ.setdefault("JAX_PLATFORMS", "cpu")
_FAST_COMPILE = "--xla_backend_optimization_level=0 --xla_llvm_disable_expensive_passes=true"
for _flag, _ok in _xla_knows(("--xla_cpu_use_fusion_emitters=false",
                              "--xla_cpu_multi_thread_eigen=false")).items():
    if _ok:
        _FAST_COMPILE += f" {_flag}"
os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {_FAST_COMPILE}".strip()

import jax  # noqa: E402

_CACHE = os.path.join(_ROOT, ".cache", "jax")
jax.config.update("jax_compilation_cache_dir", _CACHE)
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)

_FIRST = ("tests/test_paper.py::test_tiny_paper_suite_runs_end_to_end_and_resumes",
          "tests/test_cluster.py::"
          "test_two_processes_train_as_one_write_its_dataset_and_stop_when_one_is_lost")
"""The two longest tests (the paper suite, 140-215 s in the suite, and the multi-process
runs, 90-120 s), started first, so that the pytest-xdist workers run the rest of the suite
beside them instead of one idling while another finishes a long test last. (Only
tests whose fixtures are session-wide: moving a test out of its module would set a
module fixture up twice.)"""


def pytest_collection_modifyitems(config, items):
    items.sort(key=lambda item: item.nodeid not in _FIRST)  # stable: the rest keep their order
