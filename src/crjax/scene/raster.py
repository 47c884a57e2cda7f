"""Rasterisation of floor-shifted triangles into heightfield cells (`from_mesh` step 4,
described in `crjax.scene.mesh`): deterministic sampling of every triangle along rows
and edges (`segments`, `sample_points`), each sample binned into its cell, and the
per-cell verdict (occupied, height, floor) on cells or on subcells (`rasterise`)."""
from __future__ import annotations

import numpy as np

NONVERTICAL = 0.3  # |normal z| above this: a top (up) or a bottom (down) surface
CHUNK_POINTS = 1 << 18  # samples binned at a time (a few MB of float64 per array: cache-sized)


def segments(tris: np.ndarray, step: float):
    """Sampling segments covering every triangle: (start, end, count, tri) arrays.

    Rows parallel to the longest edge at most `step` apart, plus the two other edges.
    """
    t = tris.shape[0]
    opp = np.stack([np.linalg.norm(tris[:, 1] - tris[:, 2], axis=1),
                    np.linalg.norm(tris[:, 2] - tris[:, 0], axis=1),
                    np.linalg.norm(tris[:, 0] - tris[:, 1], axis=1)], axis=1)
    apex = np.argmax(opp, axis=1)
    ar = np.arange(t)
    c = tris[ar, apex]
    a = tris[ar, (apex + 1) % 3]
    b = tris[ar, (apex + 2) % 3]
    base = b - a
    blen = np.linalg.norm(base, axis=1)
    cross = np.linalg.norm(np.cross(base, c - a), axis=1)
    hgt = np.where(blen > 0, cross / np.maximum(blen, 1e-300), 0.0)
    m = np.ceil(hgt / step).astype(np.int64)  # rows 0..m
    nrow = m + 1
    tri_r = np.repeat(ar, nrow)
    k = np.arange(tri_r.size) - np.repeat(np.cumsum(nrow) - nrow, nrow)
    frac = (k / np.maximum(m[tri_r], 1))[:, None]
    start = a[tri_r] + frac * (c - a)[tri_r]
    end = b[tri_r] + frac * (c - b)[tri_r]
    # the two edges meeting at the apex
    start = np.concatenate([start, a, b])
    end = np.concatenate([end, c, c])
    tri = np.concatenate([tri_r, ar, ar])
    length = np.linalg.norm(end - start, axis=1)
    count = np.ceil(length / step).astype(np.int64) + 1
    return start, end, count, tri


def sample_points(start, end, count, sel):
    """(x, y, z, seg): the points along the selected segments (sel: index array into the
    segment arrays), one 1-D array per coordinate, and the segment of each."""
    cnt = count[sel]
    seg = np.repeat(sel, cnt)
    j = np.arange(seg.size) - np.repeat(np.cumsum(cnt) - cnt, cnt)
    u = j / np.repeat(np.maximum(cnt - 1, 1), cnt)
    s = start[sel]
    d = end[sel] - s
    return tuple(np.repeat(s[:, i], cnt) + u * np.repeat(d[:, i], cnt) for i in range(3)) + (seg,)


def rasterise(tris, normals, origin, cell, shape, fc, band_top, ceiling, sub: int = 1):
    """Per-cell (occupied, height, has_floor) of floor-shifted triangles on the grid,
    each cell judged from sub x sub subcells (`rasterise_cells` at cell / sub, where a
    subcell is occupied when any face sample falls in it). The occupied subcells of thick
    solids (those within sub - 1 subcells of a point at least sub subcells deep inside)
    occupy a cell when they say the solid covers at least half of it (at least 1/2 +
    1/(2 sub) of its subcells: a face marks the whole subcell it enters), so a thick
    solid's face falls to the nearer cell boundary instead of the outer one; thinner
    features occupy every cell where a face enters the band, and so does any connected
    piece that would otherwise occupy none. A cell's height is the highest of its
    occupied subcells'; it has floor if any subcell has. The fourth result is the
    subcells an obstacle or without floor ((H sub, W sub) bool; None for sub 1), for the
    collision field (`scene.collision`)."""
    from scipy import ndimage

    if sub == 1:
        return (*rasterise_cells(tris, normals, origin, cell, shape, fc, band_top,
                                 ceiling)[:3], None)
    h, w = shape
    occ, hgt, flo, band = rasterise_cells(tris, normals, origin, cell / sub,
                                          (h * sub, w * sub), fc, band_top, ceiling)
    blocks = lambda a: a.reshape(h, sub, w, sub).swapaxes(1, 2).reshape(h, w, sub * sub)  # noqa: E731
    depth = ndimage.distance_transform_cdt(occ, metric="chessboard")
    thick = occ & ndimage.binary_dilation(depth >= sub, iterations=sub - 1,
                                          structure=np.ones((3, 3), bool))
    major = blocks(thick).mean(axis=2) >= 0.5 + 0.5 / sub
    occupied = major | blocks(band & ~thick).any(axis=2)
    # a connected piece that occupies no cell by these rules occupies every cell it enters
    lab, n = ndimage.label(occ, structure=np.ones((3, 3), bool))
    kept = np.zeros(n + 1, bool)
    kept[np.unique(lab[np.repeat(np.repeat(occupied, sub, 0), sub, 1) & occ])] = True
    occupied |= blocks(band & ~kept[lab]).any(axis=2)
    height = np.where(occupied, blocks(np.where(occ, hgt, 0.0)).max(axis=2), 0.0)
    return occupied, height, blocks(flo).any(axis=2), occ | ~flo


def _binned_samples(tris, normals, origin, cell, shape, fc):
    """(cell id, z, normal z) of every sample above `fc`, sorted by cell then z, and the
    cells with an upward sample on the floor (`has_floor`, flat). Each sample is nudged
    against its face normal and towards the triangle's centroid before binning."""
    h, w = shape
    nudge = 1e-3 * cell
    floor_tol = max(fc, 0.02)
    nz_tri = normals[:, 2].astype(np.float32)
    nx, ny = normals[:, 0] * nudge, normals[:, 1] * nudge
    cx, cy, cz = (np.ascontiguousarray(c) for c in tris.mean(axis=1).T)
    start, end, count, seg_tri = segments(tris, cell / 2.0)
    bounds = np.concatenate([[0], np.cumsum(count)])
    has_floor = np.zeros(h * w, bool)
    keep_cell, keep_z, keep_nz = [], [], []
    s0 = 0
    nseg = count.size
    while s0 < nseg:
        s1 = int(np.searchsorted(bounds, bounds[s0] + CHUNK_POINTS, side="right")) - 1
        s1 = min(max(s1, s0 + 1), nseg)
        px, py, z, seg = sample_points(start, end, count, np.arange(s0, s1))
        s0 = s1
        tri = seg_tri[seg]
        tx, ty, tz = cx[tri] - px, cy[tri] - py, cz[tri] - z
        dist = np.sqrt(tx * tx + ty * ty + tz * tz)  # the norm of (tx, ty, tz), summed in order
        pos, inv, m = dist > 0, np.maximum(dist, 1e-300), np.minimum(nudge, dist)
        x = px - nx[tri] + np.where(pos, tx / inv, 0.0) * m
        y = py - ny[tri] + np.where(pos, ty / inv, 0.0) * m
        ix = np.clip(np.floor((x - origin[0]) / cell), 0, w - 1).astype(np.int64)
        iy = np.clip(np.floor((y - origin[1]) / cell), 0, h - 1).astype(np.int64)
        cid = iy * w + ix
        nz = nz_tri[tri]
        has_floor[cid[(nz > 0.5) & (np.abs(z) <= floor_tol)]] = True
        up = z > fc
        keep_cell.append(cid[up])
        keep_z.append(z[up])
        keep_nz.append(nz[up])
    cid = np.concatenate(keep_cell)
    z = np.concatenate(keep_z)
    order = cell_then_z_order(cid, z, h * w)
    return cid[order], z[order], np.concatenate(keep_nz)[order], has_floor


def cell_then_z_order(cid, z, ncell: int):
    """`np.lexsort((z, cid))` (stable: by cell, then z, then index), twice as fast: a
    stable sort by z, then stable radix passes over the cell id's 16-bit digits."""
    order = np.argsort(z, kind="stable")
    for shift in range(0, max(int(ncell - 1).bit_length(), 1), 16):
        digit = ((cid[order] >> shift) & 0xFFFF).astype(np.uint16)
        order = order[np.argsort(digit, kind="stable")]
    return order


def _solid_above(cid, z, nz, in_band, ncell: int) -> np.ndarray:
    """Cells whose band lies inside a solid: the nearest non-vertical surface above the
    band faces up (at equal heights, within 1 mm, upward wins)."""
    above = ~in_band & (np.abs(nz) > NONVERTICAL)
    ca, za = cid[above], z[above]
    first_cell, first_idx = np.unique(ca, return_index=True)
    z_first = np.full(ncell, np.inf)
    z_first[first_cell] = za[first_idx]
    tie = above & (nz > NONVERTICAL)
    tie_idx = np.flatnonzero(tie)
    tie_idx = tie_idx[z[tie_idx] <= z_first[cid[tie_idx]] + 1e-3]
    solid = np.zeros(ncell, bool)
    solid[cid[tie_idx]] = True
    return solid


def rasterise_cells(tris, normals, origin, cell, shape, fc, band_top, ceiling):
    """Per-cell (occupied, height, has_floor, in_band) of floor-shifted triangles on the
    grid: a cell is occupied when any sample of a face in the band falls in it (in_band)
    or the band lies inside a solid there (module docstring of `crjax.scene.mesh`).

    normals: (T, 3) unit outward normals (already flipped for inverted meshes)."""
    ncell = shape[0] * shape[1]
    cid, z, nz, has_floor = _binned_samples(tris, normals, origin, cell, shape, fc)
    height = np.zeros(ncell)
    occupied = np.zeros(ncell, bool)
    if cid.size == 0:
        return (occupied.reshape(shape), height.reshape(shape), has_floor.reshape(shape),
                occupied.reshape(shape))
    seg_start = np.searchsorted(cid, np.arange(ncell), side="left")
    seg_end = np.searchsorted(cid, np.arange(ncell), side="right")
    in_band = z <= band_top  # z > fc already
    # samples are sorted by z within a cell, so the band samples are each cell's prefix
    n_band = np.bincount(cid[in_band], minlength=ncell)
    band_cell = n_band > 0
    occupied = band_cell | _solid_above(cid, z, nz, in_band, ncell)
    cells = np.flatnonzero(occupied)
    start_i = seg_start[cells] + n_band[cells] - np.where(band_cell[cells], 1, 0)
    start_i = np.minimum(start_i, seg_end[cells] - 1)
    height[cells] = np.minimum(climb(cid, z, nz, 1.5 * cell)[start_i], ceiling)
    return (occupied.reshape(shape), height.reshape(shape), has_floor.reshape(shape),
            band_cell.reshape(shape))


def climb(cid, z, nz, gap_tol):
    """For each sample (sorted by cell, then z), the height reached by climbing its
    column through connected samples: gaps up to gap_tol, or a gap under an upward face
    or over a downward face (inside a solid)."""
    n = cid.size
    link = np.zeros(n, bool)
    same = cid[1:] == cid[:-1]
    gap = z[1:] - z[:-1]
    link[:-1] = same & ((gap <= gap_tol) | (nz[1:] > NONVERTICAL) | (nz[:-1] < -NONVERTICAL))
    idx = np.where(link, n, np.arange(n))
    return z[np.minimum.accumulate(idx[::-1])[::-1]]
