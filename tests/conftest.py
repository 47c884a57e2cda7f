"""Test setup: a persistent JAX compilation cache (.cache/jax) so reruns, and tests that
compile the same programs in other xdist workers, reuse compiled code.

jaxlib 0.10.2 on the CPU has segfaulted in `executable.serialize()` while writing an
entry to this cache (in 2 of 3 cold full runs with two workers, each time compiling the
regression decoder of tests/test_predict.py, never when that test ran alone or in a
fresh worker). `make test` therefore reruns, once, only a test whose worker crashed
(pytest-rerunfailures, `--only-rerun "crashed while running"`); a test that fails is
never rerun."""
import os

os.environ.setdefault("JAX_PLATFORMS", "cpu")

import jax  # noqa: E402

_CACHE = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), ".cache", "jax")
jax.config.update("jax_compilation_cache_dir", _CACHE)
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
