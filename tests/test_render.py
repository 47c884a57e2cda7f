"""Renderer tests: depth against embree ray casting of the exported mesh, floor maps,
shapes, texture variety, single tracing, chunked vmap, a hand-worked scene and the
one renderer cache."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from crjax.bench.render import bench_poses
from crjax.config import CameraConfig
from crjax.render import RenderOutput, make_renderer, ray_directions, render
from crjax.scene import make_scene, stack_scenes
from crjax.scene import materials as mat
from crjax.scene.export import to_mesh

GRID = (96, 96)
CELL = 0.05
POSES_PER_SCENE = 180
RES = 32


# ------------------------------------------------------------------ scenes
def _base(rng, floor=mat.FLOOR_WOOD):
    h = np.zeros(GRID)
    m = np.full(GRID, floor, np.int32)
    return h, m


def _walls(rng):
    h, m = _base(rng, mat.FLOOR_TILE)
    h[40:43, 5:60], m[40:43, 5:60] = 2.6, mat.WALL_BRICK  # wall with a doorway beyond x=60
    h[40:43, 78:96], m[40:43, 78:96] = 2.6, mat.WALL_STRIPED
    h[55:90, 50:52], m[55:90, 50:52] = 2.6, mat.WALL_PANEL
    h[10:30, 70], m[10:30, 70] = 2.6, mat.WALL_PLAIN  # 1-cell thin wall
    m[43:, :50] = mat.FLOOR_CARPET
    return h, m


def _tables(rng):
    h, m = _base(rng, mat.FLOOR_PARQUET)
    for (y0, y1, x0, x1, z, k) in [(15, 30, 15, 40, 0.75, mat.TABLE),
                                   (50, 80, 10, 30, 0.5, mat.BED),
                                   (60, 70, 55, 85, 0.45, mat.COUCH),
                                   (20, 28, 60, 68, 1.05, mat.COUNTER),
                                   (40, 44, 45, 49, 0.9, mat.CHAIR)]:
        h[y0:y1, x0:x1] = z
        m[y0:y1, x0:x1] = k
    return h, m


def _shelves(rng):
    h, m = _base(rng, mat.FLOOR_STONE)
    for (y0, y1, x0, x1, z, k) in [(5, 9, 10, 40, 1.8, mat.SHELF),
                                   (30, 60, 80, 86, 2.2, mat.SHELF),
                                   (70, 76, 20, 45, 2.6, mat.WARDROBE),
                                   (45, 52, 30, 36, 1.6, mat.APPLIANCE),
                                   (20, 23, 55, 75, 1.51, mat.SHELF)]:
        h[y0:y1, x0:x1] = z
        m[y0:y1, x0:x1] = k
    return h, m


def _clutter(rng):
    h, m = _base(rng, mat.FLOOR_LINO)
    free = rng.random(GRID) < 0.025
    free[[0, -1], :] = free[:, [0, -1]] = False  # keep the sealed border gap-free
    h[free] = rng.uniform(0.05, 2.2, free.sum())
    m[free] = rng.choice([mat.CLUTTER, mat.PLANT, mat.CHAIR], free.sum())
    h[60:63, 10:80] = rng.uniform(0.1, 1.7, (3, 70)).round(1)  # a jagged low wall
    m[60:63, 10:80] = mat.CLUTTER
    return h, m


def _hand_scenes():
    rng = np.random.default_rng(0)
    out = {}
    for name, fn in [("walls", _walls), ("tables", _tables), ("shelves", _shelves),
                     ("clutter", _clutter)]:
        h, m = fn(rng)
        out[name] = make_scene(h, m, cell=CELL, origin=(-1.0, 0.5))
    return out


def _procedural_scenes():
    try:
        from crjax.scene.procedural import procedural_scene
    except ImportError:  # written by another engineer; optional here
        return {}
    return {f"home{s}": procedural_scene(s, grid=GRID, cell=CELL) for s in (0, 1)}


@pytest.fixture(scope="module")
def scenes():
    return {**_hand_scenes(), **_procedural_scenes()}


def _poses(scene, n, rng):
    """Poses uniform in cells that are navigable for the agent radius."""
    return bench_poses(scene, n, rng=rng, jitter=0.7)


# ------------------------------------------------------------------ reference
def embree_reference(mesh, camera, poses):
    """z-depth (N, H, W), hit points (N, H, W, 3) and hit flags by trimesh + embree."""
    from trimesh.ray.ray_pyembree import RayMeshIntersector

    n = len(poses)
    dirs = np.stack([ray_directions(camera, float(p[2])) for p in poses])  # unit forward
    org = np.broadcast_to(np.concatenate([poses[:, :2], np.full((n, 1), camera.height_m)], 1)
                          [:, None, None, :], dirs.shape)
    d = dirs.reshape(-1, 3)
    o = np.ascontiguousarray(org.reshape(-1, 3))
    norm = np.linalg.norm(d, axis=1, keepdims=True)
    loc, ray, _ = RayMeshIntersector(mesh).intersects_location(o, d / norm, multiple_hits=False)
    t = np.full(d.shape[0], np.inf)
    pts = np.zeros_like(d)
    # z-depth: the ray parameter along the unit-forward direction
    t[ray] = np.einsum("ij,ij->i", loc - o[ray], d[ray]) / np.einsum("ij,ij->i", d[ray], d[ray])
    pts[ray] = loc
    hit = t <= camera.max_depth
    depth = np.where(hit, t, camera.max_depth)
    shp = dirs.shape[:3]
    return depth.reshape(shp), pts.reshape(shp + (3,)), hit.reshape(shp)


@pytest.fixture(scope="module", params=[0.0, -20.0], ids=["pitch0", "pitch-20"])
def accuracy(request, scenes):
    cam = CameraConfig(width=RES, height=RES, pitch_deg=request.param)
    fn = jax.jit(jax.vmap(make_renderer(cam), in_axes=(None, 0)))
    rng = np.random.default_rng(42)
    rows = []
    for name, scene in scenes.items():
        poses = _poses(scene, POSES_PER_SCENE, rng)
        out = jax.device_get(fn(scene, jnp.asarray(poses)))
        ref = embree_reference(to_mesh(scene), cam, poses)
        rows.append((name, poses, out, ref))
    return cam, rows


def test_depth_matches_embree(accuracy):
    cam, rows = accuracy
    errs = np.concatenate([np.abs(out.depth - ref[0]).ravel() for _, _, out, ref in rows])
    n_poses = sum(len(p) for _, p, _, _ in rows)
    assert n_poses >= 1000
    med, within = float(np.median(errs)), float(np.mean(errs <= 0.05))
    print(f"\npitch {cam.pitch_deg}: {n_poses} poses, median |err| {med * 100:.4f} cm, "
          f"{within * 100:.3f}% within 5 cm")
    assert med <= 0.01
    assert within >= 0.98
    for name, _, out, ref in rows:  # every scene on its own, a little looser
        e = np.abs(out.depth - ref[0])
        assert np.mean(e <= 0.05) >= 0.97, name
        assert out.depth.dtype == np.float32
        assert np.all(out.depth > 0) and np.all(out.depth <= cam.max_depth)


def test_floor_maps_match_embree(accuracy):
    cam, rows = accuracy
    agree, xy_err = [], []
    for _, _, out, (_depth, pts, hit) in rows:
        ref_floor = hit & (np.abs(pts[..., 2]) < 1e-3)
        agree.append((out.floor == ref_floor).ravel())
        both = out.floor & ref_floor
        xy_err.append(np.linalg.norm(out.floor_xy[both] - pts[both][:, :2], axis=-1))
        assert np.all(out.floor_xy[~out.floor] == 0)
    agree, xy_err = np.concatenate(agree), np.concatenate(xy_err)
    assert agree.mean() >= (0.999 if cam.pitch_deg == 0 else 0.98)
    assert np.median(xy_err) <= 0.01
    assert np.mean(xy_err <= 0.05) >= 0.98


# ------------------------------------------------------------------ hand-worked
def test_hand_worked_wall_floor_ceiling():
    h = np.zeros((160, 100))  # 8 m wide, so the side walls are out of view of the floor rows
    h[:, 60:] = 2.6  # a full-height wall whose face is at x = 3.0 m
    s = make_scene(h, cell=0.05)
    cam = CameraConfig(width=32, height=32, hfov_deg=90.0, height_m=1.5, pitch_deg=0.0)
    pose = np.array([1.0, 4.0, 0.0], np.float32)  # facing +x, 2.0 m from the wall face
    out = jax.device_get(render(s, pose, cam))
    f = 16.0  # (W / 2) / tan(45 deg)
    # the centre rows/columns see the wall; z-depth of a plane facing the camera is its distance
    np.testing.assert_allclose(out.depth[15:17, 15:17], 2.0, atol=1e-5)
    assert not out.floor[15:17, 15:17].any()
    # bottom row: floor at z-depth cam_h / tan(angle below the axis) = 1.5 / v
    v = (31 + 0.5 - 16) / f
    np.testing.assert_allclose(out.depth[31], 1.5 / v, atol=1e-5)
    assert out.floor[31].all()
    u = (np.arange(32) + 0.5 - 16) / f
    np.testing.assert_allclose(out.floor_xy[31, :, 0], 1.0 + 1.5 / v, atol=1e-5)
    np.testing.assert_allclose(out.floor_xy[31, :, 1], 4.0 - u * 1.5 / v, atol=1e-5)
    # top row: the ceiling at 2.6 m, z-depth (2.6 - 1.5) / v
    np.testing.assert_allclose(out.depth[0], 1.1 / v, atol=1e-5)
    assert not out.floor[0].any()
    # a row whose ray meets the floor exactly beyond the wall sees the wall instead
    v_wall = 1.5 / 2.0  # rays steeper than this reach the floor before the wall
    rows = (np.arange(32) + 0.5 - 16) / f
    wall_rows = (rows > -1.1 / 2.0) & (rows < v_wall)
    np.testing.assert_allclose(out.depth[wall_rows], 2.0, atol=1e-5)
    floor_rows = rows > v_wall
    assert out.floor[floor_rows].all() and not out.floor[~floor_rows].any()


def test_low_table_top_and_front():
    h = np.zeros((160, 100))
    h[:, 50:70] = 0.75  # a low table, front face at x = 2.5 m
    s = make_scene(h, cell=0.05)
    cam = CameraConfig(width=64, height=64, height_m=1.5)
    out = jax.device_get(render(s, np.array([1.0, 4.0, 0.0], np.float32), cam))
    f = 32.0
    v = (np.arange(64) + 0.5 - 32) / f  # downward slope of each row (z-depth t: z = 1.5 - v t)
    # x of a point at z-depth t is 1 + t: table front at t = 1.5, back at 2.5, the sealed
    # border wall's face at x = 4.95 (t = 3.95)
    checked = 0
    for i in np.nonzero(v > 0)[0]:
        vi = v[i]
        if vi > 1.0:
            exp, floor = 1.5 / vi, True  # floor before the table
        elif vi >= 0.5:
            exp, floor = 1.5, False  # the table's front face
        elif vi >= 0.3:
            exp, floor = 0.75 / vi, False  # the table top
        else:
            exp, floor = min(1.5 / vi, 3.95), 1.5 / vi < 3.95  # beyond the table
        if min(abs(vi - x) for x in (1.0, 0.5, 0.3, 1.5 / 3.95)) < 1e-3:
            continue  # grazing an edge
        np.testing.assert_allclose(out.depth[i, 20], exp, rtol=1e-5, err_msg=str(i))
        assert out.floor[i, 20] == floor, i
        checked += 1
    assert checked > 25


# ------------------------------------------------------------------ shapes and content
@pytest.mark.parametrize("wh", [(32, 32), (64, 64), (160, 120), (256, 256)])
def test_shapes_dtypes_and_variety(scenes, wh):
    w, hh = wh
    cam = CameraConfig(width=w, height=hh)
    s = scenes["walls"]
    poses = jnp.asarray(_poses(s, 3, np.random.default_rng(1)))
    out = jax.jit(jax.vmap(make_renderer(cam), in_axes=(None, 0)))(s, poses)
    assert isinstance(out, RenderOutput)
    assert out.rgb.shape == (3, hh, w, 3) and out.rgb.dtype == jnp.uint8
    assert out.depth.shape == (3, hh, w) and out.depth.dtype == jnp.float32
    assert out.floor.shape == (3, hh, w) and out.floor.dtype == jnp.bool_
    assert out.floor_xy.shape == (3, hh, w, 2) and out.floor_xy.dtype == jnp.float32
    rgb = np.asarray(out.rgb).astype(float)
    assert rgb.std() > 10 and len(np.unique(rgb.reshape(-1, 3), axis=0)) > 50
    assert np.asarray(out.floor).any()


def test_floor_materials_differ():
    cam = CameraConfig(width=64, height=64, pitch_deg=-30.0)
    pose = np.array([2.5, 2.5, 0.3], np.float32)
    imgs = {}
    for fm in mat.FLOORS:
        h = np.zeros((100, 100))
        s = make_scene(h, np.full(h.shape, fm), cell=0.05)
        out = jax.device_get(render(s, pose, cam))
        imgs[fm] = out.rgb[out.floor].astype(float)
        assert out.floor.sum() > 1500
    keys = list(imgs)
    for i in range(len(keys)):
        for j in range(i + 1, len(keys)):
            diff = np.abs(imgs[keys[i]] - imgs[keys[j]]).mean()
            assert diff > 3.0, (mat.NAMES[keys[i]], mat.NAMES[keys[j]], diff)
    # patterned floors have within-image variation
    for fm in (mat.FLOOR_WOOD, mat.FLOOR_TILE, mat.FLOOR_LINO, mat.FLOOR_PARQUET):
        assert imgs[fm].std() > 5, mat.NAMES[fm]


def test_walls_and_furniture_colours(scenes):
    cam = CameraConfig(width=64, height=64)
    fn = jax.jit(jax.vmap(make_renderer(cam), in_axes=(None, 0)))
    poses = jnp.asarray(_poses(scenes["tables"], 8, np.random.default_rng(3)))
    a = np.asarray(fn(scenes["tables"], poses).rgb).astype(float)
    b = np.asarray(fn(scenes["shelves"], poses).rgb).astype(float)
    assert np.abs(a - b).mean() > 5


# ------------------------------------------------------------------ tracing and vmap
def test_traces_once_per_shape(scenes):
    cam = CameraConfig(width=32, height=32)
    rf = make_renderer(cam)

    @chex.assert_max_traces(n=1)
    def many(scene, poses):
        return jax.vmap(rf, in_axes=(None, 0))(scene, poses)

    jf = jax.jit(many)
    rng = np.random.default_rng(5)
    for name in ("walls", "tables", "clutter"):
        for _ in range(2):
            jf(scenes[name], jnp.asarray(_poses(scenes[name], 7, rng))).depth.block_until_ready()

    @chex.assert_max_traces(n=1)
    def one(scene, pose):
        return rf(scene, pose)

    jo = jax.jit(one)
    for name in ("walls", "shelves"):
        jo(scenes[name], jnp.asarray(_poses(scenes[name], 1, rng)[0])).depth.block_until_ready()


def test_chunked_vmap_matches_single_and_scene_batches(scenes):
    cam = CameraConfig(width=32, height=32)
    rf = make_renderer(cam, chunk=4)
    s = scenes["walls"]
    poses = jnp.asarray(_poses(s, 10, np.random.default_rng(6)))  # not a multiple of 4
    batched = jax.jit(jax.vmap(rf, in_axes=(None, 0)))(s, poses)
    single = jax.jit(rf)
    for i in (0, 5, 9):
        o = single(s, poses[i])
        np.testing.assert_allclose(np.asarray(batched.depth[i]), np.asarray(o.depth), atol=1e-5)
        np.testing.assert_array_equal(np.asarray(batched.floor[i]), np.asarray(o.floor))
    # vmap over a stack of scenes, one pose each, and nested vmap scenes x poses
    stack = stack_scenes([scenes["walls"], scenes["tables"], scenes["shelves"]])
    p3 = poses[:3]
    o3 = jax.jit(jax.vmap(rf))(stack, p3)
    np.testing.assert_allclose(np.asarray(o3.depth[1]),
                               np.asarray(single(scenes["tables"], p3[1]).depth), atol=1e-5)
    conv = render(s, poses[:3], cam)  # the convenience function takes a batch of poses too
    np.testing.assert_allclose(np.asarray(conv.depth), np.asarray(batched.depth[:3]), atol=1e-5)
    nested = jax.jit(jax.vmap(jax.vmap(rf, in_axes=(None, 0)), in_axes=(0, None)))(stack, p3)
    assert nested.depth.shape == (3, 3, 32, 32)
    np.testing.assert_allclose(np.asarray(nested.depth[2, 1]),
                               np.asarray(single(scenes["shelves"], p3[1]).depth), atol=1e-5)


def test_camera_config_is_respected(scenes):
    s = scenes["walls"]
    pose = jnp.asarray(_poses(s, 1, np.random.default_rng(8))[0])
    lo = render(s, pose, CameraConfig(width=32, height=32, height_m=0.5))
    hi = render(s, pose, CameraConfig(width=32, height=32, height_m=1.5))
    assert not np.array_equal(np.asarray(lo.depth), np.asarray(hi.depth))
    down = render(s, pose, CameraConfig(width=32, height=32, pitch_deg=-30.0))
    assert np.asarray(down.floor).mean() > np.asarray(hi.floor).mean()
    near = render(s, pose, CameraConfig(width=32, height=32, max_depth=0.5))
    assert float(np.asarray(near.depth).max()) <= 0.5
    rf = make_renderer(CameraConfig(width=32, height=32), march_cells=200)
    assert rf.march_cells == 208


def test_one_renderer_cache(scenes):
    """`cached_renderer` is made once per (camera, march_cells); `jitted_renderer` (what
    `render` and `datasets.dataset.render_walks` use) is its jitted form, once per
    arguments, and selecting fields returns exactly those fields of the full output."""
    from crjax.render import cached_renderer, jitted_renderer

    cam = CameraConfig(width=32, height=32)
    assert cached_renderer(cam) is cached_renderer(cam)
    assert cached_renderer(cam, 100) is not cached_renderer(cam)
    assert cached_renderer(cam, 100).march_cells == 112
    pick = jitted_renderer(cam, batched=True, fields=["rgb", "depth"])
    assert pick is jitted_renderer(cam, batched=True, fields=("rgb", "depth"))
    s = scenes["walls"]
    poses = jnp.asarray(_poses(s, 3, np.random.default_rng(9)))
    full = render(s, poses, cam)
    rgb, depth = pick(s, poses)
    np.testing.assert_array_equal(np.asarray(rgb), np.asarray(full.rgb))
    np.testing.assert_array_equal(np.asarray(depth), np.asarray(full.depth))
    one = jitted_renderer(cam)(s, poses[1])
    np.testing.assert_array_equal(np.asarray(one.depth), np.asarray(full.depth[1]))


def test_renderer_first_made_inside_a_jit_holds_no_tracer(scenes):
    """A camera's renderer made first inside someone's jit (its constants would be
    tracers of that trace) still renders afterwards, outside it, as a fresh one does."""
    from crjax.render import cached_renderer

    cam = CameraConfig(width=32, height=40, hfov_deg=77.0)  # no other test's camera
    s = scenes["walls"]
    pose = jnp.asarray(_poses(s, 1, np.random.default_rng(3))[0])
    inside = jax.jit(lambda scene, p: cached_renderer(cam)(scene, p).depth)(s, pose)
    after = render(s, pose, cam).depth  # raised UnexpectedTracerError before the fix
    # one program and another may round the last bit differently
    np.testing.assert_allclose(np.asarray(after), np.asarray(inside), rtol=1e-6)
    fresh = jax.jit(make_renderer(cam))(s, pose).depth
    np.testing.assert_array_equal(np.asarray(after), np.asarray(fresh))
