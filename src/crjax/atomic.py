"""Atomic file writes: nothing half-written is ever visible under a final name.

Every output (dataset chunks and manifests, PNGs, GLB exports, benchmark JSON) is written
to a temporary file in the destination's directory, flushed and fsynced, given the usual
permissions (0666 minus the umask), then `os.replace`d over the final name.
`write_npz` writes a `.npz` that way, byte-identical for identical arrays; `sha256_file`
is the checksum the manifests record of such files.
"""
from __future__ import annotations

import hashlib
import os
import tempfile
import zipfile
from pathlib import Path
from typing import IO, Any, Callable, Mapping

import numpy as np

TMP_PREFIX = ".tmp-"
_ZIP_TIME = (1980, 1, 1, 0, 0, 0)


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


def write_npz(path: str | os.PathLike, arrays: Mapping[str, Any], *,
              compress: bool = True) -> None:
    """Write `arrays` as a `.npz` atomically, with fixed zip metadata so that the same
    arrays (names, order, dtypes, values) always give the same bytes. `np.load` reads it."""
    def write(f):
        ctype = zipfile.ZIP_DEFLATED if compress else zipfile.ZIP_STORED
        with zipfile.ZipFile(f, "w", compression=ctype, allowZip64=True) as zf:
            for name, value in arrays.items():
                arr = np.asarray(value)  # (np.ascontiguousarray would make 0-d arrays 1-d)
                if not arr.flags.c_contiguous:
                    arr = arr.copy(order="C")
                if arr.dtype.hasobject:
                    raise ValueError(f"array {name!r} has dtype object; not storable")
                info = zipfile.ZipInfo(name + ".npy", date_time=_ZIP_TIME)
                info.compress_type = ctype
                info.create_system = 3
                info.external_attr = 0o100644 << 16
                with zf.open(info, "w", force_zip64=arr.nbytes > (1 << 30)) as out:
                    np.lib.format.write_array(out, arr, allow_pickle=False)

    atomic_write(Path(path), write)


def sha256_file(path: str | os.PathLike) -> str:
    """The SHA-256 of a file's bytes (hex), read in 1 MiB blocks."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()
