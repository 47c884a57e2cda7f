"""Which way a mesh's faces point, and where its floors and ceiling are (`from_mesh`
steps 2 and 3).

**Orientation.** Vertices are merged by position (1e-6 m) and faces grouped into
components that share edges. A component is *closed* when every edge is walked as often
in one direction as in the other (a watertight surface, or several touching along
edges); its signed volume then says which way it is wound, and a closed component of
negative volume is inverted: its normals are flipped. An *open* component (a single-sided
floor plane, a lone wall quad) has no inside, so its winding is all there is: it is
taken as it is, except that a single-sided plane wound downwards under everything else
is taken for the lowest floor, and the open horizontal faces on the chosen floor are
turned to face up.

**Floors.** Upward horizontal faces (normal within 8 degrees of +z) are binned by height
(2 cm bins, 3-bin windows) with their area. A level is a floor candidate when its window
holds at least `FLOOR_SHARE` of the largest window's area, `FLOOR_FOOTPRINT_SHARE` of the
mesh's xy bounding box and `MIN_FLOOR_AREA`: the undersides of walls and furniture play
no part, so a slab with everything standing on it is found at its top whatever its
thickness, and a floor does not have to outweigh the furniture tops, roofs or other
storeys. Candidates closer than `body_height` above a lower one are dropped (a raised
platform is not a storey), and so is any but the lowest with less than `body_height` of
the mesh above it (a roof, the top of a ceiling slab). The storeys are what remains,
lowest first; `level` picks one. Its height is the 1 mm height cluster of its window
with the most area, so a rug or a threshold beside the floor does not move it.

**Ceiling.** The lowest horizontal level (either facing) above `body_height` over the
floor holding at least half the floor's area; None if there is none.
"""
from __future__ import annotations

import dataclasses

import numpy as np
from scipy import sparse
from scipy.sparse import csgraph

HORIZONTAL_COS = float(np.cos(np.radians(8.0)))  # faces this close to +-z are horizontal
LEVEL_BIN = 0.02  # m, height bins for floor / ceiling detection
FLOOR_SHARE = 0.5  # of the largest upward level's area
FLOOR_FOOTPRINT_SHARE = 0.05  # of the xy bounding box area
MIN_FLOOR_AREA = 0.25  # m^2
CEILING_SHARE = 0.5  # of the floor level's area
MERGE_TOL = 1e-6  # m, vertices this close are one
ON_FLOOR = 0.03  # m, open horizontal faces this close to the floor are turned up


@dataclasses.dataclass(frozen=True)
class Orientation:
    """normals (T, 3): outward unit normals, inverted closed components flipped; closed
    (T,) bool: the face belongs to a closed component; counts of components."""

    normals: np.ndarray
    closed: np.ndarray
    components: int
    closed_components: int
    inverted_components: int
    inverted_share: float  # of the closed components' area

    def summary(self) -> dict:
        return {"components": self.components, "closed_components": self.closed_components,
                "inverted_components": self.inverted_components,
                "inverted_share": round(self.inverted_share, 4)}


def _components(tris: np.ndarray):
    """(face labels (T,), count, per-edge (face, undirected edge id, direction +-1))."""
    t = tris.shape[0]
    key = np.round(tris.reshape(-1, 3) / MERGE_TOL).astype(np.int64)
    _, vid = np.unique(key, axis=0, return_inverse=True)
    f = vid.reshape(t, 3)
    a = f.reshape(-1)
    b = f[:, [1, 2, 0]].reshape(-1)
    face = np.repeat(np.arange(t), 3)
    ok = a != b  # collapsed edges of degenerate faces join nothing
    a, b, face = a[ok], b[ok], face[ok]
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    _, eid = np.unique(np.stack([lo, hi], 1), axis=0, return_inverse=True)
    eid = eid.reshape(-1)
    direction = np.where(a < b, 1, -1)
    ne = int(eid.max()) + 1 if eid.size else 0
    g = sparse.coo_matrix((np.ones(face.size), (face, t + eid)), shape=(t + ne, t + ne))
    n, lab = csgraph.connected_components(g, directed=False)
    labels = lab[:t]
    _, labels = np.unique(labels, return_inverse=True)
    return labels.reshape(-1), int(labels.max()) + 1 if t else 0, (face, eid, direction)


def orient(tris: np.ndarray, normals: np.ndarray, areas: np.ndarray) -> Orientation:
    """Fix the winding of inverted closed components (module docstring).
    tris (T, 3, 3), normals (T, 3) from the winding, areas (T,)."""
    labels, n, (face, eid, direction) = _components(tris)
    comp_edge = labels[face]
    # an edge is balanced when its directed uses cancel; a component is closed when all are
    bal = np.zeros(int(eid.max()) + 1 if eid.size else 0, np.int64)
    np.add.at(bal, eid, direction)
    open_comp = np.zeros(n, bool)
    open_comp[comp_edge[bal[eid] != 0]] = True
    c = tris.reshape(-1, 3).mean(axis=0)
    v = tris - c
    vol = np.bincount(labels, np.einsum("ij,ij->i", v[:, 0], np.cross(v[:, 1], v[:, 2])) / 6.0,
                      minlength=n)
    carea = np.bincount(labels, areas, minlength=n)
    closed = ~open_comp & (carea > 0)
    inverted = closed & (vol < 0)
    out = np.where(inverted[labels][:, None], -normals, normals)
    closed_area = float(carea[closed].sum())
    share = float(carea[inverted].sum()) / closed_area if closed_area > 0 else 0.0
    return Orientation(out, closed[labels], n, int(closed.sum()), int(inverted.sum()), share)


@dataclasses.dataclass(frozen=True)
class Level:
    """A storey's floor: height z (m, in the mesh's frame) and its upward area (m^2)."""

    z: float
    area: float


def _windows(z: np.ndarray, area: np.ndarray):
    """(bins, window area, bin of each face): area per 2 cm bin summed over 3-bin windows."""
    b = np.floor(z / LEVEL_BIN).astype(np.int64)
    bins, inv = np.unique(b, return_inverse=True)
    a = np.bincount(inv, weights=area)
    win = a.copy()
    for d in (-1, 1):
        j = np.searchsorted(bins, bins + d)
        ok = (j < bins.size) & (bins[np.minimum(j, bins.size - 1)] == bins + d)
        win[ok] += a[j[ok]]
    return bins, win, b


def _cluster_height(z: np.ndarray, area: np.ndarray) -> float:
    """Area-weighted height of the 1 mm height cluster with the most area."""
    mm = np.round(z / 1e-3).astype(np.int64)
    keys, inv = np.unique(mm, return_inverse=True)
    best = np.argmax(np.bincount(inv, weights=area))
    sel = inv == best
    return float(np.average(z[sel], weights=np.maximum(area[sel], 1e-30)))


def _candidates(z: np.ndarray, a: np.ndarray, bbox_area: float,
                body_height: float) -> list[Level]:
    """Floor candidates among faces at heights z with areas a, lowest first, none closer
    than `body_height` above the previous one."""
    if z.size == 0:
        return []
    bins, win, b = _windows(z, a)
    need = max(FLOOR_SHARE * float(win.max()), FLOOR_FOOTPRINT_SHARE * bbox_area,
               MIN_FLOOR_AREA)
    levels: list[Level] = []
    for k in np.flatnonzero(win >= need):
        sel = np.abs(b - bins[k]) <= 1
        h = _cluster_height(z[sel], a[sel])
        if not levels or h >= levels[-1].z + body_height:
            levels.append(Level(h, float(a[sel].sum())))
    return levels


def floor_levels(tris: np.ndarray, orientation: Orientation, areas: np.ndarray,
                 body_height: float) -> list[Level]:
    """The storeys' floors of a mesh, lowest first (module docstring); [] if none.

    Open faces count by their winding, except that a single-sided floor wound downwards
    under everything else is still the lowest floor (a downward open face higher up is
    a ceiling plane)."""
    nz = orientation.normals[:, 2]
    zc = tris[:, :, 2].mean(axis=1)
    xy = tris[:, :, :2].reshape(-1, 2)
    bbox = float(np.prod(xy.max(0) - xy.min(0)))
    up = nz >= HORIZONTAL_COS
    levels = _candidates(zc[up], areas[up], bbox, body_height)
    either = up | (~orientation.closed & (nz <= -HORIZONTAL_COS))
    low = _candidates(zc[either], areas[either], bbox, body_height)[:1]
    if low and (not levels or low[0].z < levels[0].z - LEVEL_BIN):
        levels = low + [lv for lv in levels if lv.z >= low[0].z + body_height]
    top = float(tris[:, :, 2].max())
    return levels[:1] + [lv for lv in levels[1:] if top - lv.z >= body_height]


def turn_floor_up(tris: np.ndarray, orientation: Orientation, floor_z: float) -> np.ndarray:
    """Normals with the open horizontal faces within `ON_FLOOR` of the floor facing up."""
    n = orientation.normals.copy()
    zc = tris[:, :, 2].mean(axis=1)
    sel = (~orientation.closed & (np.abs(n[:, 2]) >= HORIZONTAL_COS)
           & (np.abs(zc - floor_z) <= ON_FLOOR))
    n[sel] *= np.sign(n[sel, 2])[:, None]
    return n


def find_ceiling(tris: np.ndarray, normals: np.ndarray, areas: np.ndarray, floor_area: float,
                 above: float) -> float | None:
    """Lowest horizontal level (either facing) above `above` (m, floor-shifted frame) with
    `CEILING_SHARE` of the floor's area, or None."""
    zc = tris[:, :, 2].mean(axis=1)
    sel = (np.abs(normals[:, 2]) >= HORIZONTAL_COS) & (zc > above)
    if not sel.any():
        return None
    z, a = zc[sel], areas[sel]
    bins, win, b = _windows(z, a)
    ok = np.flatnonzero(win >= max(CEILING_SHARE * floor_area, MIN_FLOOR_AREA))
    if ok.size == 0:
        return None
    s = np.abs(b - bins[ok[0]]) <= 1
    return _cluster_height(z[s], a[s])
