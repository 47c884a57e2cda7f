"""What the echo models hear: the binaural log-magnitude spectrogram at a pose.

`features(scene, pose)` is the recording of the chirp at both ears (`response.record`
of `response.binaural_ir`) as `response.spectrogram` frames, laid out like an image
for the models: (frequencies, frames, 2), the left ear in channel 0. It is computed on
the fly from scene and pose, as frames are rendered, so a dataset stores no sound.
`MODEL_ECHO` is the setting the models train with: the paper's chirp and recording,
image sources to order 2 found by 512 rays, no diffuse tail (the tail costs 6 to 14
times the specular part, `python -m crjax.bench.echo`). `swap_ears` mirrors the
features as the image is mirrored by the flip augmentation (the left ear hears what the
right one heard).

    f = features(scene, pose)                   # (129, 42, 2) float32
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from .response import binaural_ir, record, spectrogram
from .signal import EchoConfig

MODEL_ECHO = EchoConfig(rays=512)
N_FFT, HOP = 256, 64


def feature_shape(config: EchoConfig = MODEL_ECHO) -> tuple[int, int, int]:
    """(frequencies, frames, ears) of `features`."""
    return (N_FFT // 2 + 1, config.samples // HOP + 1, 2)


def features(scene, pose: jax.Array, config: EchoConfig = MODEL_ECHO) -> jax.Array:
    """(frequencies, frames, 2) float32: the binaural spectrogram at `pose` (x, y, yaw)
    in the unbatched `scene`, or its `trace.Grid` (module docstring). Pure; vmap it
    over poses."""
    rec = record(binaural_ir(scene, pose, config), config)
    return jnp.moveaxis(spectrogram(rec, N_FFT, HOP), 0, -1)


def swap_ears(f: jax.Array, flip: jax.Array) -> jax.Array:
    """`f` with its ears exchanged where `flip` (the mirrored frame's sound)."""
    return jnp.where(flip, f[..., ::-1], f)
