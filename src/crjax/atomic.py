"""Atomic file writes: nothing half-written is ever visible under a final name.

Every output (dataset chunks and manifests, PNGs, GLB exports, benchmark JSON) is written
to a temporary file in the destination's directory, flushed and fsynced, given the usual
permissions (0666 minus the umask), then `os.replace`d over the final name.
"""
from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Callable, IO

TMP_PREFIX = ".tmp-"


def _file_mode() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


_FILE_MODE = _file_mode()


def _fsync_dir(d: Path) -> None:
    try:
        fd = os.open(d, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def atomic_write(path: str | os.PathLike, write: Callable[[IO[bytes]], object]) -> Path:
    """Call `write(fileobj)` on a temp file next to `path`, fsync, then `os.replace`.

    On any error the temp file is removed and the exception propagates; `path` is either
    untouched or complete. Returns `path` as a `Path`.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=TMP_PREFIX, suffix=path.suffix)
    try:
        with os.fdopen(fd, "w+b") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, _FILE_MODE)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    _fsync_dir(path.parent)
    return path


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write `data` to `path` atomically."""
    return atomic_write(path, lambda f: f.write(data))
