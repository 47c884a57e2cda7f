"""crjax.evaluate.run for the Table 1 baselines: supervised runs in `evaluate_run`
(metrics, calibration, a ground-truth oracle, the grid check) and `evaluate_depthmap`
(the tiny dataset, an independent per-frame recomputation, a hand-made corridor)."""
import json
import math
import shutil

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from crjax.config import CameraConfig
from crjax.datasets import grid as G
from crjax.datasets.replay import ReplayConfig
from crjax.evaluate import baselines as BL
from crjax.evaluate.calibrate import P_THRESHOLDS
from crjax.evaluate.depthmap import depthmap_frame, evaluate_depthmap
from crjax.evaluate.frames import eval_frames
from crjax.evaluate.metrics import Accumulator, batch_sums
from crjax.evaluate.run import evaluate_run
from crjax.evaluate.runs import CALIBRATION_FILE, EVAL_DIR, EvalError, load_run
from crjax.evaluate.tables import format_table
from crjax.render import make_renderer
from crjax.scene.core import index_scene, make_scene
from crjax.train import TrainConfig, train_and_evaluate
from crjax.train.config import REMOTE_CAMERA, REMOTE_REPLAY
from crjax.train.data import load_walk_data
from helpers import eval_data, once, shared_root

SUP_MODEL = {"kind": "supervised", "base_width": 4, "stage_sizes": [1, 1, 1, 1],
             "embed_dim": 16, "out_size": 16, "decoder_channels": 8}
EVAL = dict(frames=8, grid=16, progress=False)  # one batch of 8 frames
METRIC_KEYS = {"mae", "rmse", "within", "overestimate", "count", "iou", "pooled_iou",
               "precision", "recall", "iou_frames"}
DF_KEYS = {"mae", "rmse", "within", "overestimate", "count"}


@pytest.fixture(scope="session")
def shared_dir(tmp_path_factory):
    """Shared by all xdist workers (and with tests/test_eval_run.py: the same dataset)."""
    return shared_root(tmp_path_factory, "eval_run_shared")


@pytest.fixture(scope="session")
def data_dir(tmp_path_factory):
    return eval_data(tmp_path_factory)


@pytest.fixture(scope="session")
def shared_sup(data_dir, shared_dir):
    cfg = TrainConfig(task="supervised", model=SUP_MODEL, steps=2, batch_frames=4,
                      checkpoint_every=2, eval_every=100, log_every=1, val_frames=4)
    return once(shared_dir, "supervised", lambda wd: train_and_evaluate(
        cfg, data_dir, wd, progress=False, tensorboard=False, force=True))


@pytest.fixture
def sup_run(shared_sup, tmp_path):
    wd = tmp_path / "sup"
    shutil.copytree(shared_sup, wd)
    return wd


def _finite(x):
    return isinstance(x, (int, float)) and math.isfinite(x)


# ------------------------------------------------------------------ supervised
def test_supervised_run_trains_end_to_end(shared_sup):
    """`train_and_evaluate` of a supervised config: its summary has the BCE on every cell
    of the validation frames' floorplans and no collision-label NLL."""
    final = json.loads((shared_sup / "final.json").read_text())
    assert final["step"] == 2
    v = final["val"]
    assert math.isfinite(v["loss"]) and v["samples"] == 4 * 16 * 16 and "nll" not in v
    assert "beats_prior" not in final


def test_supervised_run_metrics_calibration_and_reuse(sup_run, data_dir):
    res = evaluate_run(sup_run, data_dir, recalibrate=True, **EVAL)
    assert res["task"] == "supervised" and res["loss"] == "floorplan"
    assert res["method"] == "Supervised" and res["step"] == 2
    assert res["grid"] == 16 and res["headings"] == 1 and res["frames"] == 8
    m = res["metrics"]
    assert set(m) == METRIC_KEYS
    for k in ("mae", "rmse", "within", "overestimate"):
        assert _finite(m[k]), (k, m[k])
    assert m["count"] > 0 and m["rmse"] >= m["mae"] * (1 - 1e-5) and m["mae"] >= 0
    assert 0.9 < res["covered_fraction"] <= 1.0 and res["points"] == 8 * 16 * 16
    assert set(res["occluded_free"]) == DF_KEYS | {"share"}
    assert set(res["chance"]) == DF_KEYS | {"train_mean"} and _finite(res["chance"]["mae"])
    cal = res["calibration"]
    assert not cal["reused"] and cal["threshold"] in P_THRESHOLDS and _finite(cal["val_iou"])
    stored = json.loads((sup_run / EVAL_DIR / CALIBRATION_FILE).read_text())
    assert stored["threshold"] == cal["threshold"] and stored["settings"]["task"] == "supervised"
    again = evaluate_run(sup_run, data_dir, **EVAL)
    assert again["calibration"]["reused"]
    np.testing.assert_equal(again["metrics"], m)
    # the stored threshold is the one used
    stored["threshold"] = 0.95
    (sup_run / EVAL_DIR / CALIBRATION_FILE).write_text(json.dumps(stored))
    forced = evaluate_run(sup_run, data_dir, **EVAL)
    assert forced["calibration"]["threshold"] == 0.95 and forced["calibration"]["reused"]
    table = format_table([res])
    assert table.splitlines()[0].startswith("| method | run") and "| Supervised |" in table


def test_supervised_grid_mismatch_is_a_clear_error(sup_run, data_dir):
    with pytest.raises(EvalError, match="grid=16"):
        evaluate_run(sup_run, data_dir, frames=8, grid=8, progress=False)


def test_supervised_ground_truth_oracle(sup_run, data_dir):
    """Logits from ground truth recomputed here (from the frame index, independently of
    the query's gt) decode to the true floorplan (IoU 1) and to DF = floorplan_df of the
    GT mask, scored on the covered points."""
    cfg, _, _ = load_run(sup_run)
    val = load_walk_data(data_dir, "val", cfg)
    rc, cam, n = cfg.replay_config(), cfg.camera, 16
    grid = G.eval_grid(n, rc)

    def gt_free(f):
        return G.frame_targets(index_scene(val.scenes, f[0]), val.pose[f[0], f[1], f[2]],
                               cam, grid)["gt_free"]

    def outputs(decode, q):
        free = jax.vmap(gt_free)(q["frame"])
        return {"floorplan_logits": jnp.where(free, -20.0, 20.0)}

    res = evaluate_run(sup_run, data_dir, split="val", outputs_fn=outputs, recalibrate=True,
                       **EVAL)
    m = res["metrics"]
    assert m["iou"] == pytest.approx(1.0) and m["pooled_iou"] == pytest.approx(1.0)
    assert m["recall"] == pytest.approx(1.0) and m["precision"] == pytest.approx(1.0)
    cov = np.asarray(G.project_grid(grid, cam)[2])
    errs = []
    for s, w, i in eval_frames(val.shape, 8, 0, "val"):
        t = G.frame_targets(index_scene(val.scenes, s), val.pose[s, w, i], cam, grid)
        df = np.asarray(BL.floorplan_df(t["gt_free"], G.grid_cell(n, rc)))
        errs.append(np.abs(df - np.asarray(t["gt_distance"]))[cov])
    errs = np.concatenate(errs)
    assert m["count"] == errs.size
    assert m["mae"] == pytest.approx(errs.mean(), rel=1e-4, abs=1e-6)
    assert m["rmse"] == pytest.approx(np.sqrt(np.mean(errs ** 2)), rel=1e-4, abs=1e-6)


# ------------------------------------------------------------------ simulated depthmap
def test_depthmap_on_the_dataset_matches_a_direct_recomputation(data_dir, tmp_path):
    out = tmp_path / "dm" / "depthmap.json"
    res = evaluate_depthmap(data_dir, camera=REMOTE_CAMERA, replay=dict(REMOTE_REPLAY),
                            out=out, **EVAL)
    assert res["method"] == "Simulated depthmap" and res["frames"] == 8 and res["grid"] == 16
    m = res["metrics"]
    assert set(m) == METRIC_KEYS
    for k in ("mae", "rmse", "within", "overestimate", "iou", "precision", "recall"):
        assert _finite(m[k]), (k, m[k])
    assert set(res["occluded_free"]) == DF_KEYS | {"share"}
    assert _finite(res["chance"]["mae"]) and res["chance"]["count"] == m["count"]
    saved = json.loads(out.read_text())
    assert saved["metrics"]["mae"] == pytest.approx(m["mae"])
    # the same numbers from baselines.depthmap_free called directly, frame by frame
    rc, cam, n = ReplayConfig(**REMOTE_REPLAY), REMOTE_CAMERA, 16
    test = load_walk_data(data_dir, "test", TrainConfig())
    grid = G.eval_grid(n, rc)
    pix, dep, cov = G.project_grid(grid, cam)
    render = jax.jit(make_renderer(cam))
    acc = Accumulator()
    for s, w, i in eval_frames(test.shape, 8, 0, "test"):
        scene, pose = index_scene(test.scenes, s), test.pose[s, w, i]
        depth = render(scene, pose).depth
        d = BL.depthmap_free(depth, cam, pix, dep, cell=G.grid_cell(n, rc))
        t = G.frame_targets(scene, pose, cam, grid)
        acc.add(batch_sums(d["df"], t["gt_distance"], cov, d["free"], t["gt_free"], cov))
    r = acc.result()
    for k in ("mae", "rmse", "within", "iou", "pooled_iou", "count"):
        assert m[k] == pytest.approx(r[k], rel=1e-5, abs=1e-7), k
    # a dict camera works, and both rows format into one table
    res2 = evaluate_depthmap(data_dir, camera=dict(width=64, height=64), **EVAL)
    assert res2["metrics"]["count"] == m["count"]
    lines = format_table([res, res2]).splitlines()
    assert len(lines) == 4 and "| Simulated depthmap | - | depthmap |" in lines[2]


def test_depthmap_bad_arguments(data_dir):
    with pytest.raises(EvalError, match="camera"):
        evaluate_depthmap(data_dir, camera=dict(width=3), **EVAL)
    with pytest.raises(EvalError, match="split"):
        evaluate_depthmap(data_dir, camera=REMOTE_CAMERA, split="nope", **EVAL)


def test_depthmap_in_an_open_corridor_is_accurate_and_blind_behind_occluders():
    """A hand-made straight corridor 2.4 m wide (walls inside the square, nothing
    occluded): the depthmap DF on visible free floor is within a few cm of the GT
    (DF = distance to the side walls minus the radius). With a pillar in the corridor,
    the floor it hides is blocked for the depthmap (free False, DF 0)."""
    cam, rc, n = CameraConfig(width=128, height=128), ReplayConfig(**REMOTE_REPLAY), 64
    pose = jnp.array([1.0, 1.5, 0.0])
    height = np.pad(np.zeros((48, 236)), 6, constant_values=3.0)  # 5 cm cells, 3 m x 12 m
    f = jax.jit(lambda sc: depthmap_frame(sc, pose, cam, rc, n))
    d = jax.device_get(f(make_scene(height)))
    vis = d["covered"] & d["gt_free"] & ~d["occluded"]
    assert vis.sum() > 1500 and not (d["occluded"] & d["gt_free"]).any()
    err = np.abs(d["df"] - d["gt_distance"])[vis]
    assert err.mean() < 0.02 and err.max() < 0.04
    assert d["gt_distance"].max() > 0.9
    assert (d["free"] == d["gt_free"])[d["covered"]].mean() > 0.99
    # a pillar 3.5 m ahead: the floor behind it is occluded, hence blocked
    height[26:34, 88:96] = 3.0
    d = jax.device_get(f(make_scene(height)))
    hidden = d["covered"] & d["gt_free"] & d["occluded"]
    assert hidden.sum() > 20
    assert not d["free"][hidden].any() and (d["df"][hidden] == 0).all()
