"""Scene statistics (`crjax.report.stats`): a hand-worked example, hand-made scenes against
analytic geometry (distance to walls and a box, the shadow of a box by 2-D ray
intersection), agreement with the baselines `crjax eval` reports, and the CLI."""
import json

import jax.numpy as jnp
import numpy as np
import pytest

from crjax.datasets.replay import ReplayConfig
from crjax.evaluate.frames import SplitData
from crjax.report import stats
from crjax.scene.core import make_scene, stack_scenes
from crjax.train.config import REMOTE_CAMERA, REMOTE_REPLAY

R = 0.18  # agent radius


def test_point_stats_hand_worked():
    d = [0.0, 0.0, 0.5, 1.5]
    free = [False, False, True, True]
    occ = [False, True, True, False]
    s = stats.point_stats(d, free, occ, chance_mean=0.4)
    assert s["free"] == 0.5 and s["df0"] == 0.5 and s["mean_df"] == pytest.approx(0.5)
    assert s["zero_mae"] == pytest.approx(0.5)
    assert s["chance_mae"] == pytest.approx((0.4 + 0.4 + 0.1 + 1.1) / 4)
    assert s["occluded_free"] == 0.25 and s["visible_free"] == 0.5
    assert s["points"] == 4 and sum(s["hist"]) == 4
    assert s["hist"][0] == 2 and s["hist"][int(0.5 / s["hist_bin"])] == 1
    assert "depthmap_mae" not in s
    # a depthmap that sees the first free point and calls the occluded one blocked
    s = stats.point_stats(d, free, occ, chance_mean=0.4, depthmap_df=[0.0, 0.0, 0.0, 1.0])
    assert s["depthmap_mae"] == pytest.approx((0.5 + 0.5) / 4)
    assert s["depthmap_chance"] == pytest.approx(0.25 / 0.5)
    with pytest.raises(ValueError, match="no covered points"):
        stats.point_stats([], [], [], 0.0)


# ------------------------------------------------------------- hand-made scenes
CELL = 0.1
SIDE = 82  # cells: the sealed border ring leaves the interior x, y in [0.1, 8.1] m
POSE = (1.0, 4.1, 0.0)  # facing +x: the square spans x 2.5..6.5, y 2.1..6.1
BOX = (3.5, 4.0, 3.6, 4.6)  # x0, x1, y0, y1 m of a full-height block


def _grid_world(n=64):
    """World (x, y) of the 64 x 64 grid points, from the grid's definition (rows far to
    near, columns left to right) and the pose, and the points inside the 90 degree view."""
    k = (np.arange(n) + 0.5) * 4.0 / n
    f = (1.5 + 4.0 - k)[:, None] * np.ones((1, n))
    left = (2.0 - k)[None, :] * np.ones((n, 1))
    x, y = POSE[0] + f, POSE[1] + left
    # pixel columns [0, W): the view's left edge (left = forward) is in, its right one out
    inside = (np.abs(left) < f - 1e-6) | (np.abs(left - f) < 1e-6)
    return x.ravel(), y.ravel(), inside.ravel()


def _scene(box: bool):
    h = np.zeros((SIDE, SIDE))
    if box:
        x0, x1, y0, y1 = (int(round(v / CELL)) for v in BOX)
        h[y0:y1, x0:x1] = 2.6
    return make_scene(h, cell=CELL, agent_radius=R)


def _stats(scene):
    data = SplitData(stack_scenes([scene]),
                     jnp.asarray(np.array(POSE, np.float32)[None, None, None]))
    d, f, o, _ = stats.split_points(data, np.zeros((1, 3), np.int32), REMOTE_CAMERA,
                                    ReplayConfig(**REMOTE_REPLAY))
    return d, f, o


def _clearance(x, y, box: bool):
    c = np.minimum.reduce([x - 0.1, 8.1 - x, y - 0.1, 8.1 - y])
    if box:
        x0, x1, y0, y1 = BOX
        dx = np.maximum.reduce([x0 - x, np.zeros_like(x), x - x1])
        dy = np.maximum.reduce([y0 - y, np.zeros_like(y), y - y1])
        c = np.minimum(c, np.hypot(dx, dy))
    return c


def _shadow(x, y):
    """Points whose 2-D segment from the camera crosses the box (slab test)."""
    x0, x1, y0, y1 = BOX
    ox, oy = POSE[0], POSE[1]
    dx, dy = x - ox, y - oy
    with np.errstate(divide="ignore", invalid="ignore"):
        tx = np.sort(np.stack([(x0 - ox) / dx, (x1 - ox) / dx]), 0)
        ty = np.where(np.abs(dy) > 1e-12, 1, 0)
        ty0 = np.where(ty, np.minimum((y0 - oy) / dy, (y1 - oy) / dy), -np.inf)
        ty1 = np.where(ty, np.maximum((y0 - oy) / dy, (y1 - oy) / dy), np.where(
            (oy > y0) & (oy < y1), np.inf, -np.inf))
    t0, t1 = np.maximum(tx[0], ty0), np.minimum(tx[1], ty1)
    return (t0 < t1) & (t0 < 1.0) & (t1 > 0.0)


def test_empty_room_matches_analytic_distance():
    d, free, occ = _stats(_scene(False))
    x, y, cov = _grid_world()
    assert len(d) == cov.sum() == 4032  # grid.coverage: 98.4 % of the square
    want = np.maximum(_clearance(x, y, False) - R, 0.0)[cov]
    assert free.all() and not occ.any()  # nothing to hide behind, nothing blocked
    assert d.mean() == pytest.approx(want.mean(), abs=2e-3)
    s = stats.point_stats(d, free, occ, chance_mean=1.0)
    assert s["visible_free"] == 1.0 and s["occluded_free"] == 0.0 and s["df0"] == 0.0


def test_box_shadow_and_distance_match_geometry():
    d, free, occ = _stats(_scene(True))
    x, y, cov = _grid_world()
    clear = _clearance(x, y, True)[cov]
    want_free = clear >= R
    want_df = np.maximum(clear - R, 0.0)
    assert len(d) == cov.sum()
    # free share: exact but for points within 1 cm of the radius contour
    near = np.abs(clear - R) < 0.01
    assert np.all((free == want_free) | near)
    assert d.mean() == pytest.approx(want_df.mean(), abs=3e-3)
    want_occ = _shadow(x, y)[cov] & want_free
    got_occ = occ & free
    assert want_occ.sum() > 100  # the box hides a real part of the square
    # they differ only by pixel quantisation: the renderer casts one ray per column (64
    # over 90 degrees), so a point less than half a column from the shadow's edge may
    # take its column's verdict
    x0, x1, y0, y1 = BOX
    edges = np.degrees(np.arctan2(np.array([y0, y1]) - POSE[1], x0 - POSE[0]))
    ang = np.degrees(np.arctan2(y - POSE[1], x - POSE[0]))[cov]
    off = np.min(np.abs(ang[:, None] - edges[None, :]), axis=1)
    assert np.all((got_occ == want_occ) | (off < 0.5 * 90.0 / 64))
    assert abs(int(got_occ.sum()) - int(want_occ.sum())) <= 0.08 * want_occ.sum()


# ------------------------------------------------------------- datasets
@pytest.fixture(scope="session")
def tiny_data(tmp_path_factory):
    """The evaluation tests' shared tiny dataset (3/1/2 scenes of 96 x 96 cells)."""
    from helpers import eval_data

    return eval_data(tmp_path_factory)


def test_dataset_stats_agree_with_eval_baselines(tiny_data):
    """The test split's all-zero MAE, chance MAE, occluded-and-free share and depthmap
    MAE are the ones `crjax eval` reports for the same frames (its depthmap evaluation)."""
    from crjax.evaluate.depthmap import evaluate_depthmap

    s = stats.dataset_stats(tiny_data, frames=24, progress=False)
    assert list(s) == ["train", "val", "test"]
    res = evaluate_depthmap(tiny_data, camera=REMOTE_CAMERA,
                            replay=ReplayConfig(**REMOTE_REPLAY), frames=24, progress=False)
    t = s["test"]
    assert t["zero_mae"] == pytest.approx(res["zero"]["mae"], rel=1e-4)
    assert t["chance_mae"] == pytest.approx(res["chance"]["mae"], rel=1e-4)
    assert t["chance_mean"] == pytest.approx(res["chance"]["train_mean"], rel=1e-4)
    assert t["occluded_free"] == pytest.approx(res["occluded_free"]["share"], rel=1e-4)
    assert t["points"] == res["metrics"]["count"]
    assert t["depthmap_mae"] == pytest.approx(res["metrics"]["mae"], rel=1e-4)
    assert t["depthmap_chance"] == pytest.approx(res["metrics"]["mae"] / res["chance"]["mae"],
                                                 rel=1e-4)
    for v in s.values():
        assert 0 <= v["free"] <= 1 and v["free"] + v["df0"] == pytest.approx(1.0, abs=0.02)


def test_cli_stats_writes_refuses_and_names_bad_split(tiny_data, tmp_path, capsys):
    from crjax import cli

    out = tmp_path / "st"
    argv = ["stats", str(tiny_data), "--out", str(out), "--frames", "8", "--no-progress"]
    assert cli.main(argv) == 0
    stdout = capsys.readouterr().out
    assert "chance MAE (m)" in stdout and "Gibson (paper)" in stdout
    assert "| depthmap MAE / chance MAE |" in stdout and "| 0.28 |" in stdout
    js = json.loads((out / "stats.json").read_text())
    assert set(js) == {"train", "val", "test"} and js["test"]["frames"] == 8
    assert (out / "df_hist.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert cli.main(argv) == 2 and "--force" in capsys.readouterr().err
    assert cli.main(argv + ["--force", "--split", "bogus"]) == 2
    assert "no split 'bogus'" in capsys.readouterr().err
