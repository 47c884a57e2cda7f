"""The evaluated frames of a split and what evaluation reads of the split.

Frames. The evaluated camera frames are `eval_frames(shape, frames, seed, split)`: a
seeded random subset, without replacement, of all (scene, walk, step) triples of the
split (every step of every walk is equally likely, turn-arounds and the last step
included), a pure function of (shape, seed, split); the first k of `frames` frames are
the set of `k` frames. Each frame is rendered with the run's camera at the true pose.

`load_split_data` reads a split's scenes and true poses (`SplitData`, no labels).
Frames go through the compiled functions in fixed batches (`batches`, EVAL_BATCH
frames, the last one padded and masked), with a progress bar (`progress_bar`).
"""
from __future__ import annotations

import zlib

import jax.numpy as jnp
import numpy as np

from .runs import EvalError

EVAL_BATCH = 8
"""Frames per compiled evaluation batch."""


def eval_frames(shape, frames: int, seed: int = 0, split: str = "test") -> np.ndarray:
    """(F, 3) int32 (scene, walk, step) of F = min(frames, S*N*T) frames of a split of
    shape (S, N, T): a seeded uniform subset without replacement of all steps of all
    walks (prefix of one permutation: fewer frames give a subset), a pure function of
    (shape, frames, seed, split), sorted by (scene, walk, step)."""
    S, N, T = (int(x) for x in shape)
    total = S * N * T
    if total == 0:
        raise EvalError(f"split {split!r} has no frames")
    rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, zlib.crc32(split.encode())])
    idx = np.sort(rng.permutation(total)[:max(int(frames), 0)])
    s, rem = np.divmod(idx, N * T)
    n, i = np.divmod(rem, T)
    return np.stack([s, n, i], -1).astype(np.int32)


def batches(frames: np.ndarray, B: int):
    """(frames (B, 3), valid (B,) bool) device batches of `frames`; the last one padded
    with frame 0 (valid False there)."""
    for k in range(0, len(frames), B):
        f = frames[k:k + B]
        valid = np.zeros(B, bool)
        valid[:len(f)] = True
        if len(f) < B:
            f = np.concatenate([f, np.repeat(frames[:1], B - len(f), 0)])
        yield jnp.asarray(f), jnp.asarray(valid)


class SplitData:
    """What evaluation needs of a split: scenes (stacked `Scene`), pose (S, N, T, 3) true
    poses (the frames are rendered and scored there), shape (S, N, T)."""

    def __init__(self, scenes, pose):
        self.scenes, self.pose = scenes, pose

    @property
    def shape(self):
        return tuple(self.pose.shape[:3])


def load_split_data(data_dir, split: str) -> SplitData:
    """Scenes and true poses of `split` of the dataset at `data_dir` (no labels needed)."""
    from crjax.datasets.dataset import DatasetError, load_split, scenes_from_chunk

    a = load_split(data_dir, split)
    if a["pose"].shape[0] == 0:
        raise DatasetError(f"{data_dir}: split {split!r} has no scenes to evaluate on")
    return SplitData(scenes_from_chunk(a), jnp.asarray(a["pose"], jnp.float32))


def progress_bar(total: int, desc: str, progress: bool):
    """A tqdm bar over `total` frames (disabled unless `progress`; not left on screen)."""
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=desc, unit="frame", dynamic_ncols=True,
                disable=not progress, leave=False)
