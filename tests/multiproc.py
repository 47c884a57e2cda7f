"""Starting the processes of a local multi-process run in a test, and cleaning them up.

    with Procs() as procs:
        procs.start(crjax("train", ...), devices=1, **cluster_env(port, 0))  # output kept
        procs.wait(timeout=300)                       # [(status, stdout, stderr)]
Every process still running when the block ends is killed (its whole process group).
"""
import os
import signal
import subprocess
import sys
import tempfile
import time

_CACHE = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), ".cache",
                      "jax")


def child_env(devices: int, **extra: str) -> dict:
    """The suite's XLA flags (and compilation cache) with `devices` host devices."""
    flags = os.environ.get("XLA_FLAGS", "")
    return dict(os.environ, JAX_PLATFORMS="cpu", JAX_COMPILATION_CACHE_DIR=_CACHE,
                JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0.5", PYTHONUNBUFFERED="1",
                XLA_FLAGS=f"{flags} --xla_force_host_platform_device_count={devices}",
                **extra)


def cluster_env(port: int, i: int, n: int = 2) -> dict:
    """The environment of process `i` of a run of `n` on a localhost coordinator."""
    return {"CRJAX_COORDINATOR": f"localhost:{port}", "CRJAX_NUM_PROCESSES": str(n),
            "CRJAX_PROCESS_ID": str(i)}


def crjax(*args: str) -> list[str]:
    return [sys.executable, "-m", "crjax", *args]


class Procs:
    def __init__(self):
        self.procs: list[subprocess.Popen] = []

    def __enter__(self):
        return self

    def start(self, argv: list[str], devices: int = 1, **env: str) -> subprocess.Popen:
        # output into files, not pipes: nothing blocks a child while no one reads
        out, err = tempfile.TemporaryFile("w+"), tempfile.TemporaryFile("w+")
        p = subprocess.Popen(argv, env=child_env(devices, **env), stdout=out, stderr=err,
                             text=True, start_new_session=True)
        p.files = (out, err)
        self.procs.append(p)
        return p

    @staticmethod
    def output(p) -> tuple[str, str]:
        texts = []
        for f in p.files:
            f.seek(0)
            texts.append(f.read())
        return tuple(texts)

    def wait(self, timeout: float, procs=None) -> list[tuple[int, str, str]]:
        """(status, stdout, stderr) of each process (all by default), within `timeout`
        seconds for all of them (TimeoutExpired otherwise)."""
        end = time.monotonic() + timeout
        out = []
        for p in procs or self.procs:
            p.wait(timeout=max(end - time.monotonic(), 0.1))
            out.append((p.returncode, *self.output(p)))
        return out

    def __exit__(self, *exc):
        for p in self.procs:
            if p.poll() is None:
                try:
                    os.killpg(p.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                p.wait()
            for f in p.files:
                f.close()
        return False
