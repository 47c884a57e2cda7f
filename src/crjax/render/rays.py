"""Camera rays and the vertical planes they are marched in (static, numpy).

With pitch 0 the rays of an image column lie in one vertical plane through the camera at
the column's azimuth: one plane per column. With pitch != 0 they do not; a set of
PLANE_OVERSAMPLE x (azimuth span / pixel) planes covering the view is marched and every
pixel uses the two planes bracketing its own azimuth (`hit.box_candidates`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from crjax.config import CameraConfig

PLANE_OVERSAMPLE = 4.0


def camera_rays(camera: CameraConfig):
    """Per-pixel ray constants (camera frame, yaw 0): forward-horizontal a, rightward b,
    vertical dz, each (H, W) float64, with a unit forward (optical axis) component, so the
    ray parameter of a hit is its z-depth. The world direction at yaw is
    (a cos(yaw) + b sin(yaw), a sin(yaw) - b cos(yaw), dz), see `ray_directions`."""
    W, H = camera.width, camera.height
    f = (W / 2.0) / math.tan(math.radians(camera.hfov_deg) / 2.0)
    u = (np.arange(W) + 0.5 - W / 2.0) / f
    v = (np.arange(H) + 0.5 - H / 2.0) / f
    p = math.radians(camera.pitch_deg)
    a = np.broadcast_to((math.cos(p) + v * math.sin(p))[:, None], (H, W))
    b = np.broadcast_to(u[None, :], (H, W))
    dz = np.broadcast_to((math.sin(p) - v * math.cos(p))[:, None], (H, W))
    return a.astype(np.float64), b.astype(np.float64), dz.astype(np.float64)


def ray_directions(camera: CameraConfig, yaw: float) -> np.ndarray:
    """(H, W, 3) float64 world ray directions at `yaw`, scaled to a unit forward
    component (a hit at parameter t has z-depth t). For tests and reference renderers."""
    a, b, dz = camera_rays(camera)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.stack([a * cy + b * sy, a * sy - b * cy, dz], -1)


@dataclass(frozen=True, eq=False)
class PlaneLayout:
    """The vertical planes of a camera and each pixel's planes.

    level: pitch 0 (one plane per column, exact). planes: number of planes P.
    phi: (P,) azimuth of each plane (ccw from the yaw). lo, hi, near: (H, W) int64 the
    planes bracketing each pixel's azimuth and the nearer of the two (all three the
    pixel's column when level)."""

    level: bool
    planes: int
    phi: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    near: np.ndarray


def plane_layout(camera: CameraConfig, phi: np.ndarray, planes: int | None = None) -> PlaneLayout:
    """The planes marched for `camera` whose pixels have azimuth offsets phi (H, W):
    one per column at pitch 0, else `planes` (default about PLANE_OVERSAMPLE per pixel of
    azimuth, at least W, at most 16 W) evenly spanning phi."""
    W, H = camera.width, camera.height
    if camera.pitch_deg == 0.0:
        cols = np.broadcast_to(np.arange(W)[None, :], (H, W))
        return PlaneLayout(True, W, phi[0], cols, cols, cols)
    pmin, pmax = float(phi.min()), float(phi.max())
    span = max(pmax - pmin, 1e-6)
    hfov = math.radians(camera.hfov_deg)
    P = int(planes or min(max(W, math.ceil(PLANE_OVERSAMPLE * W * span / hfov)), 16 * W))
    qf = (phi - pmin) / span * (P - 1)
    lo = np.clip(np.floor(qf), 0, P - 1).astype(np.int64)
    hi = np.clip(lo + 1, 0, P - 1)
    near = np.clip(np.round(qf), 0, P - 1).astype(np.int64)
    return PlaneLayout(False, P, np.linspace(pmin, pmax, P), lo, hi, near)
