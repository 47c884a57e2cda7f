"""XLA settings for the CPU that must be made before JAX starts.

    from crjax.hostflags import set_xla_flags
    set_xla_flags(host_devices=os.cpu_count())      # before the first `import jax`

- host devices: `--xla_force_host_platform_device_count=N` splits the CPU into N XLA
  devices, so walks, renders and training batches shard over every core;
- `YNN_OFF` turns off XLA's YNNPACK library fusions on the CPU. With them (the default
  of jaxlib 0.10) the CPU-scale remote model's train step ran 1.2-1.3x slower on this
  project's 2-core Xeon (`python -m crjax.bench.train`), and the walk kernel's speed is
  the same either way. The flag is added only where the installed jaxlib knows it (an
  unknown flag aborts XLA), found by its name in jaxlib's shared library.

Flags already in XLA_FLAGS are left alone, and nothing changes once JAX is imported.
"""
from __future__ import annotations

import mmap
import os
import sys
from pathlib import Path

YNN_OFF = "--xla_cpu_experimental_ynn_fusion_type="
GIVEN = os.environ.get("XLA_FLAGS")
"""XLA_FLAGS as this process found them (None: unset), before `set_xla_flags` added
to them: what a child process that makes its own choice of flags should start with."""


def _jaxlib_knows(flag: str) -> bool:
    """Whether the installed jaxlib's libraries contain the flag's name."""
    import importlib.util

    spec = importlib.util.find_spec("jaxlib")
    if spec is None or not spec.submodule_search_locations:
        return False
    name = flag.lstrip("-").split("=")[0].encode()
    for lib in sorted(Path(next(iter(spec.submodule_search_locations))).glob("*.so")):
        try:
            with open(lib, "rb") as f, mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as m:
                if m.find(name) >= 0:
                    return True
        except (OSError, ValueError):
            continue
    return False


def set_xla_flags(host_devices: int | None = None, *, ynn_off: bool = True) -> str:
    """Add the host-device count (when > 1) and `YNN_OFF` to XLA_FLAGS unless already
    set or JAX is already imported; returns the resulting XLA_FLAGS."""
    flags = os.environ.get("XLA_FLAGS", "")
    if "jax" in sys.modules:
        return flags
    if host_devices and host_devices > 1 and "xla_force_host_platform_device_count" not in flags:
        flags = f"{flags} --xla_force_host_platform_device_count={int(host_devices)}"
    if ynn_off and "xla_cpu_experimental_ynn_fusion_type" not in flags and _jaxlib_knows(YNN_OFF):
        flags = f"{flags} {YNN_OFF}"
    os.environ["XLA_FLAGS"] = flags.strip()
    return os.environ["XLA_FLAGS"]
