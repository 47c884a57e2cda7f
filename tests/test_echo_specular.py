"""`crjax.echo.specular` against pyroomacoustics' image-source method (a test-only
dependency): every arrival to second order, its time within one sample and its level
within 1 dB, in a shoebox room."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from crjax.echo import specular
from crjax.scene import make_scene

pra = pytest.importorskip("pyroomacoustics")
CELL = 0.1
FS = 16000
C = 343.0


@jax.jit
def _run(scene, src, rcv, refl, dirs):
    cands = specular.distinct(src, *specular.ray_planes(scene, src, dirs, 2), 128)
    return specular.arrivals(scene, src, rcv, cands, refl)


def _ours(scene, source, receiver, alpha, rays=2048):
    """(length, gain, order) of the sound paths to second order (one compile for every
    room of the same grid)."""
    refl = jnp.full((33, 1), np.sqrt(1.0 - alpha), jnp.float32)  # one band
    dirs = jnp.asarray(specular.sphere_directions(rays))
    a = _run(scene, jnp.asarray(source, jnp.float32), jnp.asarray(receiver, jnp.float32),
             refl, dirs)
    keep = np.asarray(a.valid)
    return (np.asarray(a.length)[keep], np.asarray(a.gain)[keep, 0], np.asarray(a.order)[keep])


def _images(room, source, receiver):
    """(distance, amplitude, order) of pyroomacoustics' image sources in `room`."""
    room.add_source(source)
    room.add_microphone(receiver)
    room.image_source_model()
    s = room.sources[0]
    dist = np.linalg.norm(s.images - np.asarray(receiver)[:, None], axis=0)
    return dist, s.damping[0] / (4 * np.pi * dist), s.orders


def _pra(dims, source, receiver, alpha, order=2):
    return _images(pra.ShoeBox(dims, fs=FS, materials=pra.Material(alpha), max_order=order,
                               air_absorption=False), source, receiver)


@pytest.mark.parametrize("alpha", [0.2, 0.5])
def test_a_shoebox_matches_pyroomacoustics_to_second_order(alpha):
    h, w, ceiling = 42, 52, 2.6  # interior 5.0 x 4.0 x 2.6 m (the border cells are walls)
    scene = make_scene(np.zeros((h, w), np.float32), cell=CELL, ceiling=ceiling)
    src = np.array([1.3, 1.7, 1.5])  # no path meets an edge (where two walls meet)
    for ear in (np.array([1.37, 1.8, 1.43]), np.array([1.29, 1.6, 1.43])):
        length, gain, order = _ours(scene, src, ear, alpha)
        inner = np.array([CELL, CELL, 0.0])  # pyroomacoustics' room starts at 0
        d_ref, g_ref, o_ref = _pra([5.0, 4.0, ceiling], src - inner, ear - inner, alpha)
        assert len(length) == len(d_ref) == 25
        for d, g, o in zip(d_ref, g_ref, o_ref, strict=True):
            k = int(np.argmin(np.abs(length - d)))
            assert abs(length[k] - d) / C * FS < 1.0, (d, length[k])
            assert abs(20 * np.log10(gain[k] / g)) < 1.0, (d, gain[k], g)
            assert order[k] == o


def _pra_l_room(corners, ceiling, source, receiver, alpha, order=2):
    room = pra.Room.from_corners(np.array(corners, float).T, fs=FS, max_order=order,
                                 materials=pra.Material(alpha), air_absorption=False)
    room.extrude(ceiling, materials=pra.Material(alpha))
    return _images(room, source, receiver)


def test_an_l_shaped_room_checks_each_image_for_visibility():
    # the L: 5 x 2 m along the bottom, 2.5 x 2 m more on its left above; walls elsewhere
    corners = [(0, 0), (5, 0), (5, 2), (2.5, 2), (2.5, 4), (0, 4)]
    ceiling, alpha = 2.6, 0.3
    height = np.full((42, 52), 3.0, np.float32)
    height[1:21, 1:51] = 0.0  # y in [0.1, 2.1), x in [0.1, 5.1): the bottom bar
    height[21:41, 1:26] = 0.0  # y in [2.1, 4.1), x in [0.1, 2.6): the left arm
    scene = make_scene(height, cell=CELL, ceiling=ceiling)
    inner = np.array([CELL, CELL, 0.0])
    # a source in the bar; an ear in the arm, around the corner (no direct path), and
    # one in the bar
    src = np.array([4.03, 1.07, 1.5]) + inner
    for ear, direct in ((np.array([1.17, 3.23, 1.43]), 0), (np.array([3.71, 1.52, 1.43]), 1)):
        length, gain, order = _ours(scene, src, ear + inner, alpha)
        d_ref, g_ref, o_ref = _pra_l_room(corners, ceiling, src - inner, ear, alpha)
        assert (o_ref == 0).sum() == (order == 0).sum() == direct
        assert len(length) == len(d_ref), (sorted(length), sorted(d_ref))
        for d, g, o in zip(d_ref, g_ref, o_ref, strict=True):
            k = int(np.argmin(np.abs(length - d)))
            assert abs(length[k] - d) / C * FS < 1.0, (d, length[k])
            assert abs(20 * np.log10(gain[k] / g)) < 1.0, (d, gain[k], g)
            assert order[k] == o
