"""What depends on frequency, in octave bands: the materials' absorption, the air's, and
the shadow of the head at each ear; and the bands' split of a spectrum.

Absorption coefficients (energy) in octave bands 125 Hz to 4 kHz are the table of
F. A. Everest and K. C. Pohlmann, *Master Handbook of Acoustics* (absorption
coefficients of common building materials); the 8 kHz band repeats the 4 kHz value.
crjax's materials (`crjax.scene.materials`) map onto its rows in `MATERIAL_ROWS`.
Air absorption is ISO 9613-1's at 20 degrees C and 70 % relative humidity (dB/km at the
octave centres). The head is Brown and Duda's spherical-head shadow (1998): at angle
theta between the ear's axis and the sound's direction, |H| = |1 + i a w / (2 w0)| /
|1 + i w / (2 w0)| with a = 1.05 + 0.95 cos(theta * 180 / 150) and w0 = c / r for a head
of radius r = 8.75 cm: no change at low frequencies; towards high ones up to +6 dB
facing the sound and -20 dB behind the head (-14.7 dB at the 8 kHz band's centre).
"""
from __future__ import annotations

import numpy as np

from crjax.scene import materials as mat

BANDS_HZ = (125.0, 250.0, 500.0, 1000.0, 2000.0, 4000.0, 8000.0)

ABSORPTION = {  # Everest & Pohlmann, 125 Hz ... 4 kHz (+ 8 kHz = 4 kHz)
    "plaster, smooth": (0.013, 0.015, 0.02, 0.03, 0.04, 0.05, 0.05),
    "brick, unglazed": (0.03, 0.03, 0.03, 0.04, 0.05, 0.07, 0.07),
    "plywood panel": (0.28, 0.22, 0.17, 0.09, 0.10, 0.11, 0.11),
    "wood floor": (0.15, 0.11, 0.10, 0.07, 0.06, 0.07, 0.07),
    "concrete or terrazzo floor": (0.01, 0.01, 0.015, 0.02, 0.02, 0.02, 0.02),
    "linoleum on concrete": (0.02, 0.03, 0.03, 0.03, 0.03, 0.02, 0.02),
    "carpet, heavy, on concrete": (0.02, 0.06, 0.14, 0.37, 0.60, 0.65, 0.65),
    "fabric, medium velour": (0.07, 0.31, 0.49, 0.75, 0.70, 0.60, 0.60),
    "glass, heavy plate": (0.18, 0.06, 0.04, 0.03, 0.02, 0.02, 0.02),
    "gypsum board on studs": (0.29, 0.10, 0.05, 0.04, 0.07, 0.09, 0.09),
}

MATERIAL_ROWS = {
    mat.VOID: "plaster, smooth", mat.WALL_PLAIN: "plaster, smooth",
    mat.WALL_STRIPED: "plaster, smooth", mat.WALL_BRICK: "brick, unglazed",
    mat.WALL_PANEL: "plywood panel", mat.FLOOR_WOOD: "wood floor",
    mat.FLOOR_TILE: "concrete or terrazzo floor", mat.FLOOR_CARPET: "carpet, heavy, on concrete",
    mat.FLOOR_STONE: "concrete or terrazzo floor", mat.FLOOR_PARQUET: "wood floor",
    mat.FLOOR_CONCRETE: "concrete or terrazzo floor", mat.FLOOR_LINO: "linoleum on concrete",
    mat.FLOOR_RUG: "carpet, heavy, on concrete", mat.TABLE: "plywood panel",
    mat.BED: "fabric, medium velour", mat.COUCH: "fabric, medium velour",
    mat.SHELF: "plywood panel", mat.WARDROBE: "plywood panel", mat.CLUTTER: "plywood panel",
    mat.CHAIR: "plywood panel", mat.COUNTER: "plywood panel", mat.PLANT: "fabric, medium velour",
    mat.APPLIANCE: "glass, heavy plate",
}
"""{material id: its ABSORPTION row}; ids not named are "plaster, smooth"."""
CEILING_ROW = "gypsum board on studs"

AIR_DB_PER_KM = (0.34, 1.13, 2.80, 4.98, 9.02, 22.9, 76.6)
"""ISO 9613-1, 20 degrees C, 70 % relative humidity, at BANDS_HZ."""
HEAD_RADIUS = 0.0875  # m


def absorption_table() -> np.ndarray:
    """(NUM_MATERIALS + 1, bands) energy absorption of each material id, the ceiling's
    last (the row `trace.CEILING` = -1 indexes)."""
    rows = [ABSORPTION[MATERIAL_ROWS.get(m, "plaster, smooth")] for m in range(mat.NUM_MATERIALS)]
    return np.array(rows + [ABSORPTION[CEILING_ROW]], np.float32)


def reflection_table() -> np.ndarray:
    """The amplitude reflection coefficients sqrt(1 - absorption) of `absorption_table`."""
    return np.sqrt(1.0 - absorption_table())


def air(length, xp=np):
    """(..., bands) amplitude factor of the air over `length` (m, (...))."""
    db = np.asarray(AIR_DB_PER_KM, np.float32) * 1e-3
    return 10.0 ** (-xp.asarray(length)[..., None] * db / 20.0)


def head_shadow(cos_theta, speed: float = 343.0, xp=np):
    """(..., bands) amplitude of Brown and Duda's head shadow at each band centre for a
    sound at angle theta to the ear's axis (module docstring)."""
    theta = xp.arccos(xp.clip(xp.asarray(cos_theta), -1.0, 1.0))
    a = 1.05 + 0.95 * xp.cos(theta * (180.0 / 150.0))
    x = 2 * np.pi * np.asarray(BANDS_HZ, np.float32) * HEAD_RADIUS / (2.0 * speed)
    return xp.sqrt((1.0 + (a[..., None] * x) ** 2) / (1.0 + x * x))


def band_weights(freqs: np.ndarray) -> np.ndarray:
    """(bands, len(freqs)) weights that split a spectrum into the octave bands: raised
    cosines in log-frequency between neighbouring centres, the lowest band all below
    its centre and the highest all above; they sum to 1 at every frequency."""
    x = np.log2(np.maximum(np.asarray(freqs, np.float64), 1e-3) / BANDS_HZ[0])
    b = np.arange(len(BANDS_HZ))[:, None]
    w = np.where(np.abs(x - b) < 1, np.cos(0.5 * np.pi * (x - b)) ** 2, 0.0)
    w[0] = np.where(x <= 0, 1.0, w[0])
    w[-1] = np.where(x >= len(BANDS_HZ) - 1, 1.0, w[-1])
    return w.astype(np.float32)
