"""What the agent emits and records: the echo settings (`EchoConfig`) and the chirp.

The paper's setting, after the visual-echoes work: a 3 ms sweep from 20 Hz to 20 kHz
emitted at the agent, recorded by two ears 0.2 m apart at the camera's height for the
first 60 ms. `chirp(config)` is the exponential (logarithmic) sweep of Farina,
x(t) = sin(2 pi f0 T / ln(f1 / f0) (exp(t ln(f1 / f0) / T) - 1)), with 10 % raised-cosine
fades at both ends so that it starts and stops at 0.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np


@dataclasses.dataclass(frozen=True)
class EchoConfig:
    """fs: sample rate (Hz); chirp_s, f0, f1: the sweep's length (s) and its start and end
    frequencies (Hz); duration_s: the recorded response (s); ear_spacing: the distance
    between the ears (m), on the line through the agent perpendicular to its heading;
    ear_height: their height above the floor (m); speed: the speed of sound (m/s);
    max_order: the highest order of the specular reflections; rays: the rays whose
    reflections find them (`specular`); paths: the most distinct paths of the highest
    order checked at each ear, half as many of each order below (the nearest images
    where the rays found more); tail_rays, tail_bounces, scattering,
    tail_from_s: the diffuse tail's rays (0: none), their reflections, the share of
    reflections scattered, and when it starts (`diffuse`, `response.diffuse_tail`)."""

    fs: int = 44100
    chirp_s: float = 0.003
    f0: float = 20.0
    f1: float = 20000.0
    duration_s: float = 0.060
    ear_spacing: float = 0.2
    ear_height: float = 1.5
    speed: float = 343.0
    max_order: int = 2
    rays: int = 2048
    paths: int = 128
    tail_rays: int = 0
    tail_bounces: int = 32
    scattering: float = 0.5
    tail_from_s: float = 0.010

    def __post_init__(self):
        for name in ("fs", "chirp_s", "f0", "f1", "duration_s", "ear_spacing", "ear_height",
                     "speed"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"EchoConfig.{name} must be a positive number (got {v!r})")
        if self.f0 >= self.f1:
            raise ValueError(f"EchoConfig: the sweep must rise, f0 < f1 (got f0={self.f0}, "
                             f"f1={self.f1})")
        if self.fs <= 2 * self.f1:
            raise ValueError(f"EchoConfig: a sample rate of {self.fs} Hz cannot hold the "
                             f"chirp's {self.f1:g} Hz (it needs more than {2 * self.f1:g} Hz)")
        if self.chirp_s >= self.duration_s:
            raise ValueError(f"EchoConfig: the chirp ({self.chirp_s} s) must be shorter "
                             f"than the recording ({self.duration_s} s)")
        if not (0.0 <= self.scattering <= 1.0 and self.tail_rays >= 0):
            raise ValueError(f"EchoConfig: scattering must lie in [0, 1] and tail_rays be "
                             f">= 0 (got {self.scattering!r}, {self.tail_rays!r})")
        for name in ("max_order", "rays", "paths", "tail_bounces"):
            v = getattr(self, name)
            if not (isinstance(v, int) and not isinstance(v, bool) and v >= 1):
                raise ValueError(f"EchoConfig.{name} must be a positive integer (got {v!r})")

    @property
    def samples(self) -> int:
        """Samples of the recorded response."""
        return int(round(self.duration_s * self.fs))


def chirp(config: EchoConfig) -> np.ndarray:
    """The emitted sweep (module docstring): (round(chirp_s * fs),) float32 in [-1, 1]."""
    n = int(round(config.chirp_s * config.fs))
    t = np.arange(n) / config.fs
    rate = math.log(config.f1 / config.f0)
    x = np.sin(2 * np.pi * config.f0 * config.chirp_s / rate
               * (np.exp(t * rate / config.chirp_s) - 1.0))
    fade = max(1, int(0.1 * n))
    ramp = 0.5 - 0.5 * np.cos(np.pi * np.arange(fade) / fade)
    x[:fade] *= ramp
    x[n - fade:] *= ramp[::-1]
    return x.astype(np.float32)
