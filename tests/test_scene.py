import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import ndimage

from crjax.scene import (
    SceneError,
    centre_clearance,
    clearance_lower_bound,
    distance_function,
    fit_to_grid,
    lattice_edt,
    make_scene,
    navigable,
    obstacle_vertices,
    stack_scenes,
)
from helpers import exact_clearance, room_scene_arrays


def test_lattice_edt_matches_scipy():
    rng = np.random.default_rng(0)
    for frac in (0.01, 0.1):
        mask = rng.random((70, 90)) < frac
        ours = np.asarray(lattice_edt(mask, 0.025, 10.0))
        ref = ndimage.distance_transform_edt(~mask, sampling=0.025)
        np.testing.assert_allclose(ours, ref, atol=1e-5)
    # clipping at max_dist
    mask = np.zeros((50, 50), bool)
    mask[0, 0] = True
    ours = np.asarray(lattice_edt(mask, 0.1, 2.0))
    ref = np.minimum(ndimage.distance_transform_edt(~mask, sampling=0.1), 2.0)
    np.testing.assert_allclose(ours, ref, atol=1e-5)


def test_host_transform_is_the_device_transform_bit_for_bit():
    """make_scene's host transform (scipy's nearest points) equals the compiled one on
    random masks (empty, sparse, dense; clipped and not) and on a scene's vertices, and
    both match scipy's distances."""
    from crjax.scene.core import host_lattice_edt

    rng = np.random.default_rng(1)
    masks = [rng.random((61, 83)) < f for f in (0.0, 0.002, 0.05, 0.5)]
    masks.append(obstacle_vertices(room_scene_arrays() > 0.05))
    for mask in masks:
        for spacing, max_dist in ((0.025, 4.0), (0.1, 0.35), (0.025, 10.0)):
            host = host_lattice_edt(mask, spacing, max_dist)
            dev = np.asarray(lattice_edt(mask, spacing, max_dist))
            assert host.dtype == dev.dtype == np.float32
            np.testing.assert_array_equal(host.view(np.uint32), dev.view(np.uint32))
            if mask.any():
                ref = np.minimum(ndimage.distance_transform_edt(~mask, sampling=spacing),
                                 max_dist)
                np.testing.assert_allclose(host, ref, atol=1e-5)
            else:
                assert np.all(host == np.float32(max_dist))
    s = make_scene(room_scene_arrays(), cell=0.05)  # its vertices: masks[-1]
    np.testing.assert_array_equal(np.asarray(s.obstacle_dist),
                                  np.asarray(lattice_edt(masks[-1], 0.025, 4.0)))


def test_distance_function_matches_scipy_and_brute_force():
    h = room_scene_arrays()
    s = make_scene(h, cell=0.05)
    obst = h > 0.05
    ref_vertex = ndimage.distance_transform_edt(~obstacle_vertices(obst), sampling=0.025)
    r = 0.18
    ref_df = np.maximum(ref_vertex[1::2, 1::2] - r, 0.0)
    np.testing.assert_allclose(np.asarray(distance_function(s, r)), ref_df, atol=1e-5)
    # the lattice argument: vertex EDT at cell centres == exact point-to-square distance
    iy, ix = np.mgrid[0:64, 0:64]
    centres = np.stack([(ix.ravel() + 0.5) * 0.05, (iy.ravel() + 0.5) * 0.05], 1)
    exact = exact_clearance(h, 0.05, (0, 0), centres, window=12).reshape(64, 64)
    ours = np.asarray(centre_clearance(s))
    near = exact < 0.55
    np.testing.assert_allclose(ours[near], exact[near], atol=1e-5)
    assert np.array_equal(np.asarray(navigable(s, r))[near], (exact >= r)[near])
    # 0 exactly where not navigable
    df = np.asarray(distance_function(s, r))
    assert np.all(df[exact < r] == 0) and np.all(df[exact > r + 1e-4] > 0)


def test_clearance_lower_bound_is_a_tight_lower_bound():
    h = room_scene_arrays()
    s = make_scene(h, cell=0.05)
    rng = np.random.default_rng(1)
    xy = rng.uniform(0.1, 3.1, size=(20000, 2))
    lb = np.asarray(jax.vmap(lambda p: clearance_lower_bound(s, p))(jnp.asarray(xy, jnp.float32)))
    exact = exact_clearance(h, 0.05, (0, 0), xy, window=12)
    near = exact < 0.55  # the brute force looks 12 cells (0.6 m) around each point
    assert (exact[near] - lb[near]).min() >= -1e-5, "the bound must never exceed the true clearance"
    band = (exact > 0.1) & (exact < 0.3)  # where collisions of a 0.18 m agent are decided
    err = exact[band] - lb[band]
    # measured: median 1.6 mm, 99th percentile 1.1 cm, worst 2.3 cm (near concave corners)
    assert np.median(err) < 0.003 and np.percentile(err, 99) < 0.013 and err.max() < 0.03


def test_make_scene_errors_and_border():
    with pytest.raises(SceneError, match="2-D"):
        make_scene(np.zeros(5))
    with pytest.raises(SceneError, match="NaN"):
        make_scene(np.full((8, 8), np.nan))
    with pytest.raises(SceneError, match=">= 0"):
        make_scene(-np.ones((8, 8)))
    with pytest.raises(SceneError, match="cell"):
        make_scene(np.zeros((8, 8)), cell=-1.0)
    with pytest.raises(SceneError, match="material shape"):
        make_scene(np.zeros((8, 8)), np.zeros((4, 4), int))
    with pytest.raises(SceneError, match="no free start"):
        make_scene(np.zeros((6, 6)), cell=0.05)  # too small for a 0.18 m agent
    s = make_scene(np.zeros((20, 20)), cell=0.05)
    hh = np.asarray(s.height)
    assert hh[0].min() == hh[-1].min() == hh[:, 0].min() == hh[:, -1].min() == pytest.approx(2.6)
    with pytest.raises(SceneError, match="larger than the grid"):
        fit_to_grid(np.zeros((30, 30)), np.zeros((30, 30), int), (20, 40))
    hp, mp = fit_to_grid(np.zeros((10, 10)), np.full((10, 10), 9), (20, 20))
    assert hp.shape == (20, 20) and hp[0, 0] > 0 and hp[10, 10] == 0
    with pytest.raises(SceneError, match="one grid shape"):
        stack_scenes([make_scene(np.zeros((20, 20))), make_scene(np.zeros((24, 20)))])


def test_reachable_is_largest_component():
    h = np.zeros((40, 60), np.float32)
    h[:, 20] = 2.6  # split into a small (cols 1..19) and a large room (21..58)
    s = make_scene(h, cell=0.05)
    reach = np.asarray(s.reachable)
    assert reach[:, 25:55].any() and not reach[:, :20].any()
