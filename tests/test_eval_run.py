"""crjax.evaluate.run: evaluating trained runs (remote and egocentric), calibration reuse,
a ground-truth oracle end to end, the frame selection and `crjax eval`."""
import dataclasses
import json
import math
import shutil

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from crjax import cli
from crjax.datasets import grid as G
from crjax.evaluate import runs
from crjax.evaluate.calibrate import EPS_CANDIDATES
from crjax.evaluate.frames import eval_frames, load_split_data
from crjax.evaluate.run import evaluate_run
from crjax.evaluate.runs import CALIBRATION_FILE, EVAL_DIR, EvalError, load_run
from crjax.evaluate.tables import format_table
from crjax.scene.core import DEFAULT_AGENT_RADIUS, distance_at, index_scene
from crjax.train.data import load_walk_data
from helpers import eval_data, shared_ego_run, shared_remote_run, tiny

EVAL = dict(frames=8, grid=16, headings=8, progress=False)  # one batch of 8 frames


@pytest.fixture(scope="session")
def data_dir(tmp_path_factory):
    return eval_data(tmp_path_factory)


@pytest.fixture(scope="session")
def shared_run(tmp_path_factory):
    """The tiny trained remote classification run (read only: copy it to modify it)."""
    return shared_remote_run(tmp_path_factory)


@pytest.fixture
def remote_run(shared_run, tmp_path):
    """A private copy of the trained run."""
    wd = tmp_path / "run"
    shutil.copytree(shared_run, wd)
    return wd


def _finite(x):
    return isinstance(x, (int, float)) and math.isfinite(x)


# ------------------------------------------------------------------ remote
def test_remote_classification_metrics_calibration_and_reuse(remote_run, data_dir):
    res = evaluate_run(remote_run, data_dir, recalibrate=True, **EVAL)
    assert res["task"] == "remote" and res["loss"] == "classification" and res["step"] == 6
    assert res["frames"] == 8 and res["grid"] == 16 and res["headings"] == 8
    m = res["metrics"]
    for k in ("mae", "rmse", "within", "overestimate", "iou", "pooled_iou", "recall"):
        assert k in m
    for k in ("mae", "rmse", "within", "overestimate"):
        assert _finite(m[k]), (k, m[k])
    assert m["count"] > 0 and m["rmse"] >= m["mae"] >= 0 and 0 <= m["within"] <= 1
    assert 0.9 < res["covered_fraction"] <= 1.0  # the paper's camera covers ~98 %
    assert res["points"] == 8 * 16 * 16 and m["count"] == round(res["covered_fraction"] * 2048)
    o = res["occluded_free"]
    assert 0 <= o["share"] <= 1 and o["count"] <= m["count"]
    ch = res["chance"]
    assert _finite(ch["train_mean"]) and ch["train_mean"] >= 0 and _finite(ch["mae"])
    assert ch["count"] == m["count"]
    cal = res["calibration"]
    assert not cal["reused"] and 0 < cal["epsilon"] < 1 and _finite(cal["threshold"])
    # files: calibration + metrics, valid JSON
    calf = remote_run / EVAL_DIR / CALIBRATION_FILE
    stored = json.loads(calf.read_text())
    assert stored["epsilon"] == pytest.approx(cal["epsilon"])
    assert stored["settings"]["step"] == 6 and "chance" in stored
    saved = json.loads((remote_run / EVAL_DIR / "test_metrics.json").read_text())
    assert saved["metrics"]["mae"] == pytest.approx(m["mae"])
    # a second evaluation reuses the stored calibration and gives the same numbers
    again = evaluate_run(remote_run, data_dir, **EVAL)
    assert again["calibration"]["reused"]
    np.testing.assert_equal(again["metrics"], res["metrics"])  # NaN == NaN here
    np.testing.assert_equal(again["chance"], res["chance"])
    # a stored calibration is what is used: a different epsilon changes nothing else
    stored["epsilon"] = 0.99
    calf.write_text(json.dumps(stored))
    forced = evaluate_run(remote_run, data_dir, **EVAL)
    assert forced["calibration"]["epsilon"] == 0.99 and forced["calibration"]["reused"]
    # other settings (here the frame seed) recalibrate by themselves
    other = evaluate_run(remote_run, data_dir, **{**EVAL, "seed": 1})
    assert not other["calibration"]["reused"] and other["seed"] == 1
    table = format_table([res, other])
    lines = table.splitlines()
    assert len(lines) == 4 and lines[0].startswith("| run") and "remote/classification" in lines[2]


def _oracle(data, camera, K, loss):
    """Independent ground truth at the queried points: invert the pixel + depth given to
    the model back to the floor (pitch-0 camera), look up the frame's scene at that world
    point, and answer what a perfect model of `loss` would: all probability mass on
    round(gt / 0.25) at every heading; the exact step count gt / 0.25 (regression, in
    the loss's space); P(occupied) ~ 1 exactly where the point is not free."""
    assert camera.pitch_deg == 0.0
    f = (camera.width / 2.0) / math.tan(math.radians(camera.hfov_deg) / 2.0)

    def outputs(decode, q):
        z = q["depth"]
        fwd, left = z, -(q["pixel"][..., 0] - camera.width / 2.0) * z / f

        def frame(fr, fw, le):
            s, n, i = fr[0, 0], fr[0, 1], fr[0, 2]
            pose = data.pose[s, n, i]
            c, sn = jnp.cos(pose[2]), jnp.sin(pose[2])
            xy = jnp.stack([pose[0] + c * fw - sn * le, pose[1] + sn * fw + c * le], -1)
            return distance_at(index_scene(data.scenes, s), xy, 0.0)

        clear = jax.vmap(frame)(q["frame"], fwd, left)
        gt = jnp.maximum(clear - DEFAULT_AGENT_RADIUS, 0.0)
        lab = jnp.clip(jnp.round(gt / 0.25).astype(jnp.int32), 0, K - 1)
        steps = gt / 0.25
        reg = jnp.log1p(steps) if loss == "regression_l1" else steps
        return {"logits": 40.0 * (jax.nn.one_hot(lab, K) - 1.0), "regression": reg,
                "free_logit": jnp.where(clear >= DEFAULT_AGENT_RADIUS, -20.0, 20.0)}

    return outputs


def _with_loss(monkeypatch, loss):
    """Evaluate the trained run as if it had been trained with `loss` (the remote model
    has all three heads, so the parameters fit any remote loss)."""
    real = runs.load_run

    def load(wd):
        cfg, state, record = real(wd)
        return dataclasses.replace(cfg, loss=loss), state, record

    monkeypatch.setattr(runs, "load_run", load)


@pytest.mark.parametrize("loss", ["classification", "regression_l1", "regression_l2",
                                  "free_space"])
def test_ground_truth_oracle_end_to_end(remote_run, data_dir, monkeypatch, loss):
    """Oracle outputs (ground truth recomputed from the model's pixel and depth inputs)
    decode to the ground truth: classification to the rounded GT (MAE within the rounding
    bound and equal to the rounding error computed here independently), regression to
    the GT itself, free space to the true floorplan (IoU 1). Validates grid, projection,
    pixel/depth inputs, decoding and metrics end to end, for every remote loss."""
    wd = remote_run
    cfg, _, _ = load_run(wd)
    _with_loss(monkeypatch, loss)
    K = cfg.replay_config().num_classes
    val = load_walk_data(data_dir, "val", cfg)  # the oracle is calibrated and scored on val
    res = evaluate_run(wd, data_dir, split="val", outputs_fn=_oracle(val, cfg.camera, K, loss),
                       recalibrate=True, **EVAL)
    assert res["loss"] == loss
    m = res["metrics"]
    # the ground truth of the scored points, computed here
    frames = eval_frames(val.shape, EVAL["frames"], 0, "val")
    grid = G.eval_grid(EVAL["grid"], cfg.replay_config())
    c = np.asarray(G.project_grid(grid, cfg.camera)[2])
    gts, frees = [], []
    for s, n, i in frames:
        t = G.frame_targets(index_scene(val.scenes, s), val.pose[s, n, i], cfg.camera, grid)
        gts.append(np.asarray(t["gt_distance"])[c])
        frees.append(np.asarray(t["gt_free"])[c])
    gts, frees = np.concatenate(gts), np.concatenate(frees)
    assert m["count"] == gts.size and (gts > 0).sum() > 0 and frees.any()
    assert res["zero"]["mae"] == pytest.approx(gts.mean(), rel=1e-4, abs=1e-7)
    assert res["zero"]["count"] == gts.size
    assert res["all_free"]["pooled_iou"] == pytest.approx(frees.mean(), rel=1e-5)
    assert res["all_free"]["recall"] == 1.0
    pf = res["per_frame"]  # per-frame sums in frame order: every frame has the covered points
    assert pf["count"] == [int(c.sum())] * len(frames)
    assert sum(pf["abs_err"]) / sum(pf["count"]) == pytest.approx(m["mae"], rel=1e-5, abs=1e-7)
    if loss == "classification":
        errs = np.abs(0.25 * np.clip(np.round(gts / 0.25), 0, K - 1) - gts)
        np.testing.assert_allclose(pf["abs_err"], errs.reshape(len(frames), -1).sum(1),
                                   rtol=1e-4, atol=1e-5)
        assert m["mae"] < 0.13 and m["within"] == 1.0
        assert m["mae"] == pytest.approx(errs.mean(), rel=1e-3, abs=1e-6)
        assert m["rmse"] == pytest.approx(np.sqrt(np.mean(errs ** 2)), rel=1e-3, abs=1e-6)
    elif loss.startswith("regression"):
        assert m["mae"] < 1e-4 and m["within"] == 1.0 and "epsilon" not in res["calibration"]
    else:
        assert m["iou"] == pytest.approx(1.0) and m["pooled_iou"] == pytest.approx(1.0)
        assert m["recall"] == pytest.approx(1.0) and 0 < res["calibration"]["threshold"] < 1
        assert math.isfinite(m["mae"])


@pytest.mark.parametrize("loss", ["classification", "free_space"])
def test_calibration_scores_match_the_evaluation_and_are_optimal(remote_run, data_dir,
                                                                 monkeypatch, loss):
    """Evaluated on the val frames it was calibrated on, the run scores exactly the val
    MAE / IoU the calibration recorded (two code paths: the candidate search and the
    metrics accumulator), and no other floorplan setting written into calibration.json
    does better on val, while the DF does not depend on the floorplan's setting."""
    _with_loss(monkeypatch, loss)
    res = evaluate_run(remote_run, data_dir, split="val", recalibrate=True, **EVAL)
    cal, m = res["calibration"], res["metrics"]
    assert m["mae"] == pytest.approx(cal["val_mae"], rel=1e-4, abs=1e-6)
    assert m["iou"] == pytest.approx(cal["val_iou"], rel=1e-4, abs=1e-6)
    f = remote_run / EVAL_DIR / CALIBRATION_FILE
    stored = json.loads(f.read_text())
    if loss == "classification":
        assert "floorplan_epsilon" in cal and "df_threshold" not in cal
        trials = [{"floorplan_epsilon": e, "threshold": thr}
                  for e in (0.05, 0.5, 0.95, cal["epsilon"]) for thr in (0.0, 0.25)]
    else:
        assert "df_threshold" in cal and "floorplan_epsilon" not in cal
        trials = [{"threshold": thr} for thr in (0.1, 0.5, 0.9)]
    for trial in trials:
        f.write_text(json.dumps({**stored, **trial}))
        r = evaluate_run(remote_run, data_dir, split="val", **EVAL)
        assert r["calibration"]["reused"]
        assert r["metrics"]["iou"] <= cal["val_iou"] + 1e-6, trial
        assert r["metrics"]["mae"] == pytest.approx(m["mae"], rel=1e-6, abs=1e-7), trial


# ------------------------------------------------------------------ egocentric
def test_egocentric_run(data_dir, tmp_path, tmp_path_factory, monkeypatch):
    wd = tmp_path / "ego"
    shutil.copytree(shared_ego_run(tmp_path_factory), wd)
    res = evaluate_run(wd, data_dir, **EVAL)
    assert res["task"] == "egocentric" and res["frames"] == 8 and res["points"] == 8
    m = res["metrics"]
    assert m["count"] == 8
    for k in ("mae", "rmse", "within", "overestimate"):
        assert _finite(m[k]), (k, m[k])
    assert "iou" not in m and "occluded_free" not in res
    assert 0 < res["calibration"]["epsilon"] < 1
    assert _finite(res["chance"]["train_mean"]) and _finite(res["chance"]["mae"])
    assert (wd / EVAL_DIR / "test_metrics.json").is_file()
    assert "egocentric/classification" in format_table(res)
    # the regression decoding on the same parameters (the model has both heads)
    _with_loss(monkeypatch, "regression_l1")
    reg = evaluate_run(wd, data_dir, **EVAL)
    assert reg["loss"] == "regression_l1" and "epsilon" not in reg["calibration"]
    assert reg["metrics"]["count"] == 8 and _finite(reg["metrics"]["mae"])


# ------------------------------------------------------------------ frames, errors, CLI
def test_eval_frames_are_seeded_uniform_subsets():
    a = eval_frames((2, 3, 50), 40, seed=0, split="test")
    assert a.shape == (40, 3) and a.dtype == np.int32
    np.testing.assert_array_equal(a, eval_frames((2, 3, 50), 40, seed=0, split="test"))
    assert len({tuple(x) for x in a}) == 40  # no repeats
    assert (a[:, 0] < 2).all() and (a[:, 1] < 3).all() and (a[:, 2] < 50).all()
    assert not np.array_equal(a, eval_frames((2, 3, 50), 40, seed=0, split="val"))
    assert not np.array_equal(a, eval_frames((2, 3, 50), 40, seed=1, split="test"))
    small = {tuple(x) for x in eval_frames((2, 3, 50), 10, seed=0, split="test")}
    assert small <= {tuple(x) for x in a}  # fewer frames: a subset
    assert len(eval_frames((1, 1, 5), 256)) == 5  # capped at all frames


def test_missing_run_or_checkpoint_is_a_clear_error(tmp_path, data_dir):
    with pytest.raises(EvalError, match="no crjax training run"):
        load_run(tmp_path / "nothing")
    wd = tmp_path / "empty"
    wd.mkdir()
    (wd / "config.json").write_text(json.dumps({"config": tiny().to_dict(),
                                                "dataset_fingerprint": None}))
    with pytest.raises(EvalError, match="no checkpoint"):
        evaluate_run(wd, data_dir, **EVAL)


def test_a_run_is_restored_once_and_again_when_its_checkpoint_changes(remote_run,
                                                                      monkeypatch):
    """`load_run` restores a checkpoint once and serves it again, but restores again (or
    fails as the checkpoint now says) once a checkpoint file, the run record or the
    arrays (donated to a train step) changed."""
    from crjax.train import TrainError, loop

    calls = []
    real = loop.restore_checkpoint
    monkeypatch.setattr(loop, "restore_checkpoint", lambda *a: calls.append(a[3]) or real(*a))
    leaves = lambda wd: jax.tree.leaves(load_run(wd)[1])  # noqa: E731
    first = leaves(remote_run)
    assert all(x is y for x, y in zip(leaves(remote_run), first, strict=True))
    assert len(calls) == 1
    ck = remote_run / "checkpoints" / str(calls[0]) / "state"
    data = max((p for p in ck.rglob("*") if p.is_file()), key=lambda p: p.stat().st_size)
    data.write_bytes(data.read_bytes())  # the same bytes, written again
    again = leaves(remote_run)
    assert len(calls) == 2 and not any(x is y for x, y in zip(again, first, strict=True))
    for x, y in zip(again, first, strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    for x in again:
        x.delete()  # as a train step's donation would
    assert all(not x.is_deleted() for x in leaves(remote_run)) and len(calls) == 3
    cfg = remote_run / "config.json"
    text = cfg.read_text()
    cfg.write_text(json.dumps(dict(json.loads(text), dataset_fingerprint="another")))
    with pytest.raises(TrainError, match="different run"):
        load_run(remote_run)
    cfg.write_text(text)
    assert len(leaves(remote_run)) == len(first) and len(calls) == 4  # served again
    data.write_bytes(b"garbage")
    with pytest.raises(TrainError, match="corrupt"):
        load_run(remote_run)


def test_cli_eval_prints_a_table_and_errors_in_one_line(remote_run, data_dir, tmp_path,
                                                        capsys):
    wd = remote_run
    rc = cli.main(["eval", "--workdir", str(wd), "--data", str(data_dir), "--frames", "8",
                   "--grid", "16", "--headings", "8", "--no-progress"])
    out, err = capsys.readouterr()
    assert rc == 0, err
    lines = out.strip().splitlines()
    assert lines[0].startswith("| run |") and len(lines) == 4 and "remote/classification" in out
    assert lines[3].startswith("DF MAE / predicting 0 = ") and "over 8 frames" in lines[3]
    assert (wd / EVAL_DIR / "test_metrics.json").is_file()
    rc = cli.main(["eval", "--workdir", str(tmp_path / "missing"), "--data", str(data_dir)])
    out, err = capsys.readouterr()
    assert rc == 2
    errs = err.strip().splitlines()
    assert len(errs) == 1 and errs[0].startswith("error: ") and "no crjax training run" in err


def test_heading_information_compares_true_and_random_headings(shared_run, data_dir,
                                                               monkeypatch):
    from crjax.evaluate.heading import heading_information, random_headings
    from crjax.train.data import make_batch_fn, step_key

    r = heading_information(shared_run, data_dir)
    final = json.loads((shared_run / "final.json").read_text())["val"]
    # the true-heading NLL is training's own validation NLL, on the same samples
    assert r["nll_true"] == pytest.approx(final["nll"], rel=1e-6)
    assert r["samples"] == final["samples"] > 0
    assert r["use_angle"] and r["step"] == 6
    assert r["gain"] == pytest.approx(r["nll_random"] - r["nll_true"]) and r["gain"] != 0
    # only the headings change, to uniform ones
    cfg, _, _ = load_run(shared_run)
    val = load_walk_data(data_dir, "val", cfg)
    fn = make_batch_fn(cfg, train=False)
    a, b = fn(val, step_key(0, 0)), random_headings(fn)(val, step_key(0, 0))
    for k in a:
        if k != "heading":
            np.testing.assert_array_equal(np.asarray(a[k]), np.asarray(b[k]))
    h = np.asarray(b["heading"])
    assert (h >= -np.pi).all() and (h < np.pi).all()
    assert not np.allclose(h, np.asarray(a["heading"]))
    real = runs.load_run
    monkeypatch.setattr(runs, "load_run", lambda wd: (
        dataclasses.replace(real(wd)[0], loss="regression_l1"),) + real(wd)[1:])
    with pytest.raises(EvalError, match="remote classification"):
        heading_information(shared_run, data_dir)
    from crjax.evaluate.heading import action_information

    with pytest.raises(EvalError, match="action information needs an egocentric "
                                         "classification run"):
        action_information(shared_run, data_dir)  # a remote run


def _np_df(probs, eps):
    """The paper's decoding, written out in NumPy: DF = 0.25 m x the first t at which the
    max over headings of the cumulative P reaches eps (the last class if none does)."""
    reach = np.cumsum(probs, -1).max(-2) >= eps
    t = np.where(reach.any(-1), reach.argmax(-1), probs.shape[-1] - 1)
    return 0.25 * t


def test_decode_rules_match_a_numpy_decoding(remote_run, data_dir):
    from crjax.evaluate.heading import decode_rules
    from crjax.evaluate.predict import predict_remote

    d = decode_rules(remote_run, data_dir, frames=8, grid=16, headings=8)
    assert d["headings"] == 8 and d["frames"] == 8 and d["step"] == 6
    preds = {s: predict_remote(remote_run, data_dir, eval_frames(
        load_split_data(data_dir, s).shape, 8, 0, s), split=s, grid=16, headings=8)
        for s in ("val", "test")}

    def mae(p, eps, pred):
        return np.abs(_np_df(p, eps) - pred["gt"])[:, pred["covered"]].mean()

    for name, reduce in (("paper", lambda p: p),
                         ("mean over headings", lambda p: p.mean(-2, keepdims=True))):
        r = d["rules"][name]
        val = [mae(reduce(preds["val"]["probs"]), e, preds["val"])
               for e in EPS_CANDIDATES]
        assert r["val_mae"] == pytest.approx(min(val), abs=1e-6)
        assert mae(reduce(preds["val"]["probs"]), r["epsilon"], preds["val"]) == \
            pytest.approx(min(val), abs=1e-6)
        test = preds["test"]
        assert r["mae"] == pytest.approx(mae(reduce(test["probs"]), r["epsilon"], test),
                                         abs=1e-6)
        # each test frame's summed error over its covered points, pooled back to the MAE
        err = np.abs(_np_df(reduce(test["probs"]), r["epsilon"]) - test["gt"])
        per = err[:, test["covered"]]
        np.testing.assert_allclose(r["per_frame"]["abs_err"], per.sum(1), rtol=1e-5)
        assert r["per_frame"]["count"] == [int(test["covered"].sum())] * 8
        assert sum(r["per_frame"]["abs_err"]) / sum(r["per_frame"]["count"]) == \
            pytest.approx(r["mae"], rel=1e-5)
    assert d["rules"][d["chosen"]]["val_mae"] == min(r["val_mae"] for r in d["rules"].values())
    t = preds["test"]
    assert d["zero_mae"] == pytest.approx(float(t["gt"][:, t["covered"]].mean()))
