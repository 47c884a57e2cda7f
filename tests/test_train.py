"""Training: schedule, one step per head, overfitting, checkpoints, resume, bad input."""
import json
import re

import jax
import numpy as np
import pytest

from crjax.config import ConfigError
from crjax.datasets import dataset
from crjax.train import TrainConfig, TrainError, train_and_evaluate
from crjax.train.data import load_walk_data, make_batch_fn, step_key
from crjax.train.loop import CKPT_DIR, METRICS_FILE, StepMetrics
from crjax.train.step import init_state, make_train_step, schedule, train_program
from helpers import eval_data

TINY_MODEL = {"base_width": 4, "stage_sizes": [1, 1, 1, 1], "fpn_dim": 8, "mlp": [16, 16]}
TINY_EGO = {"kind": "egocentric", "base_width": 4, "stage_sizes": [1, 1]}


def tiny(**kw) -> TrainConfig:
    base = dict(model=TINY_MODEL, steps=6, batch_frames=4, points_per_frame=8,
                checkpoint_every=3, eval_every=100, log_every=2, val_frames=4)
    base.update(kw)
    return TrainConfig(**base)


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory):
    return eval_data(tmp_path_factory)  # read only: the evaluation tests share it


@pytest.fixture(scope="module")
def walks(data_dir):
    return load_walk_data(data_dir, "train", tiny())


# ------------------------------------------------------------------ schedule
def test_schedule_values():
    cfg = tiny(steps=1000)
    lr = schedule(cfg)
    assert float(lr(0)) == pytest.approx(2e-5, rel=1e-6)
    assert float(lr(300)) == pytest.approx(2e-4, rel=1e-6)
    assert float(lr(1000)) == pytest.approx(1e-5, rel=1e-6)
    vals = np.array([float(lr(s)) for s in range(0, 1001, 10)])
    assert np.all(np.diff(vals[:31]) > 0) and np.all(np.diff(vals[30:]) < 0)
    # the half-cosine midpoints
    assert float(lr(150)) == pytest.approx((2e-5 + 2e-4) / 2, rel=1e-5)
    assert float(lr(650)) == pytest.approx((2e-4 + 1e-5) / 2, rel=1e-5)


def test_config_errors_name_the_field(tmp_path):
    with pytest.raises(ConfigError, match="train.loss"):
        TrainConfig(loss="hinge")
    with pytest.raises(ConfigError, match="train.loss"):
        TrainConfig(task="egocentric", loss="free_space", model={"kind": "egocentric"})
    with pytest.raises(ConfigError, match="model.image_size"):
        TrainConfig(model={"image_size": [128, 128]})
    with pytest.raises(ConfigError, match="replay"):
        TrainConfig(replay={"cap": 0})
    with pytest.raises(ConfigError, match="unknown fields"):
        TrainConfig.from_dict({"stpes": 3})
    p = tmp_path / "bad.json"
    p.write_text("{not json")
    with pytest.raises(ConfigError, match="not valid JSON"):
        TrainConfig.load(p)
    cfg = tiny()
    assert TrainConfig.from_dict(json.loads(json.dumps(cfg.to_dict()))) == TrainConfig.from_dict(
        cfg.to_dict())


# ------------------------------------------------------------------ batches
def test_batches_are_deterministic_and_rendered_exactly(walks, data_dir):
    cfg = tiny()
    fn = make_batch_fn(cfg, train=False)
    a = fn(walks, step_key(0, 5))
    b = fn(walks, step_key(0, 5))
    for k in a:
        np.testing.assert_array_equal(np.asarray(a[k]), np.asarray(b[k]))
    c = fn(walks, step_key(0, 6))
    assert not np.array_equal(np.asarray(a["frame"]), np.asarray(c["frame"]))
    # frames are exactly what the dataset's renderer gives for the stored pose
    arrays = dataset.load_split(data_dir, "train")
    for f, img in zip(np.asarray(a["frame"]), np.asarray(a["image"]), strict=True):
        s, n, i = f
        scene = dataset.scene_from_arrays(arrays, int(s))
        rgb, _ = dataset.render_walks(scene, arrays["pose"][s, n, i:i + 1], cfg.camera)
        np.testing.assert_array_equal(rgb[0], img)
    m = np.asarray(a["mask"])
    assert m.any()
    lab = np.asarray(a["label"])[m]
    assert lab.min() >= 0 and lab.max() <= 10
    px = np.asarray(a["pixel"])[m]
    assert (px >= 0).all() and (px[:, 0] < cfg.camera.width).all()


def test_flip_mirrors_pixels_headings_and_image(walks):
    cfg = tiny(shift_frac=0.0, jitter_m=0.0)
    plain = make_batch_fn(cfg, train=False)(walks, step_key(1, 0))
    aug = make_batch_fn(cfg, train=True)(walks, step_key(1, 0))
    np.testing.assert_array_equal(np.asarray(plain["frame"]), np.asarray(aug["frame"]))
    W = cfg.camera.width
    flipped = 0
    for b in range(cfg.batch_frames):
        pi, ai = np.asarray(plain["image"][b]), np.asarray(aug["image"][b])
        m = np.asarray(plain["mask"][b])
        if np.array_equal(pi, ai) and not np.array_equal(pi, pi[:, ::-1]):
            np.testing.assert_allclose(aug["pixel"][b][m], plain["pixel"][b][m], atol=1e-5)
            continue
        flipped += 1
        np.testing.assert_array_equal(ai, pi[:, ::-1])
        np.testing.assert_allclose(aug["pixel"][b][m, 0], W - plain["pixel"][b][m, 0], atol=1e-4)
        np.testing.assert_allclose(aug["pixel"][b][m, 1], plain["pixel"][b][m, 1], atol=1e-5)
        np.testing.assert_allclose(aug["heading"][b][m], -plain["heading"][b][m], atol=1e-6)
    assert flipped >= 1  # 4 fair coins: P(no flip) = 1/16 for this fixed key; it flips


def test_occupied_points_label_only_truly_occupied_points(walks, data_dir):
    """The privileged-occupancy diagnostic appends points after the method's own (which
    stay bit-identical), and labels 0 only points that scipy's distance transform of the
    stored heightfield, reached by back-projecting the pixel by hand, calls occupied."""
    from scipy import ndimage

    M = 48
    base = make_batch_fn(tiny(), train=False)(walks, step_key(2, 0))
    occ = make_batch_fn(tiny(occupied_points=M), train=False)(walks, step_key(2, 0))
    P = tiny().points_per_frame
    for k in ("pixel", "heading", "depth", "label", "mask"):
        assert occ[k].shape[1] == P + M
        np.testing.assert_array_equal(np.asarray(occ[k][:, :P]), np.asarray(base[k]))
    np.testing.assert_array_equal(np.asarray(occ["image"]), np.asarray(base["image"]))
    arrays = dataset.load_split(data_dir, "train")
    cam, radius, tol = tiny().camera, 0.18, 0.08  # tol: cell-centre EDT vs the exact lattice
    f = (cam.width / 2) / np.tan(np.radians(cam.hfov_deg) / 2)
    labelled = free = 0
    for b, (s, n, i) in enumerate(np.asarray(occ["frame"])):
        scene = dataset.scene_from_arrays(arrays, int(s))
        x0, y0 = np.asarray(scene.origin, np.float64)
        c = float(scene.cell)
        obstacle = np.asarray(scene.height) > float(scene.floor_clearance)
        clear = ndimage.distance_transform_edt(~obstacle) * c - c / 2
        px, d = np.asarray(occ["pixel"][b, P:], np.float64), np.asarray(occ["depth"][b, P:])
        left = -(px[:, 0] - cam.width / 2) / f * d
        X, Y, yaw = np.asarray(arrays["pose"][s, n, i], np.float64)
        wx = X + np.cos(yaw) * d - np.sin(yaw) * left
        wy = Y + np.sin(yaw) * d + np.cos(yaw) * left
        iy = np.clip(((wy - y0) / c).astype(int), 0, obstacle.shape[0] - 1)
        ix = np.clip(((wx - x0) / c).astype(int), 0, obstacle.shape[1] - 1)
        ref = clear[iy, ix]
        m = np.asarray(occ["mask"][b, P:])
        inside = (px[:, 0] >= 0) & (px[:, 0] < cam.width) & (px[:, 1] < cam.height)
        assert (np.asarray(occ["label"][b, P:])[m] == 0).all()
        assert (ref[m] < radius + tol).all()  # labelled: occupied
        assert (ref[~m & inside] > radius - tol).all()  # in view, not labelled: free
        labelled += int(m.sum())
        free += int((~m & inside).sum())
    assert labelled >= 10 and free >= 10
    with pytest.raises(ConfigError, match="occupied_points"):
        tiny(occupied_points=4, loss="regression_l1")
    assert "occupied_points" not in tiny().to_dict()  # old run records stay valid


# ------------------------------------------------------------------ steps
@pytest.mark.parametrize("loss", ["classification", "regression_l1", "regression_l2",
                                  "free_space"])
def test_one_remote_step_per_head(walks, loss):
    cfg = tiny(loss=loss, model={**TINY_MODEL, "use_angle": loss != "free_space"})
    # a regression head starts at 0 steps: a batch whose labels are all 0 rightly has no
    # gradient, so take the first batch with a positive label
    make = make_batch_fn(cfg)
    for i in range(32):
        batch = make(walks, step_key(0, i))
        if (loss == "free_space"
                or (np.asarray(batch["label"])[np.asarray(batch["mask"])] > 0).any()):
            break
    else:
        pytest.fail("no batch with a positive label in 32 tries")
    state = init_state(cfg, jax.random.key(0))
    p0 = jax.tree.map(np.asarray, state.params)
    step = make_train_step(cfg)
    state, m = step(state, batch)
    assert int(state.step) == 1
    assert np.isfinite(float(m["loss"])) and float(m["count"]) > 0
    assert float(m["grad_norm"]) > 0 and float(m["update_norm"]) > 0
    changed = jax.tree.map(lambda a, b: not np.array_equal(a, np.asarray(b)), p0, state.params)
    assert any(jax.tree.leaves(changed))


def test_runs_differing_outside_the_step_fields_share_one_compiled_step(walks):
    """Configs that differ in everything but the step's own fields (schedule, length,
    seed, bookkeeping) share one compiled train and eval step, and each steps as a
    program built from its whole config would, bit for bit, at its own learning rate."""
    from crjax.train.step import make_eval_step, schedule_params

    a = tiny()
    b = tiny(steps=8, lr_init=1e-3, lr_peak=5e-3, lr_end=1e-4, warmup_frac=0.25, seed=3,
             checkpoint_every=7, keep_checkpoints=3, log_every=5, eval_every=9, val_frames=8,
             flip=False, shift_frac=0.0, jitter_m=0.0)
    assert make_eval_step(a) is make_eval_step(b)
    batch = make_batch_fn(a)(walks, step_key(0, 0))
    shared, alone = make_train_step(b), train_program.__wrapped__(b)  # b's full config
    sched = jax.numpy.asarray(schedule_params(b))
    s1 = init_state(b, jax.random.key(0))
    s2 = jax.tree.map(jax.numpy.copy, s1)  # each program donates its own copy
    for k in range(4):
        s1, m1 = shared(s1, batch)
        s2, m2 = alone(s2, batch, sched)
        # the paper's schedule, by hand: a half cosine up over 2 steps, down over 6
        up, down = k / 2, max(k - 2, 0) / 6
        want = (1e-3 + (5e-3 - 1e-3) * (1 - np.cos(np.pi * up)) / 2 if k < 2
                else 1e-4 + (5e-3 - 1e-4) * (1 + np.cos(np.pi * down)) / 2)
        assert float(m1["lr"]) == pytest.approx(want, rel=1e-6)
    for x, y in zip(jax.tree.leaves((s1, m1)), jax.tree.leaves((s2, m2)), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    assert train_program(a) is train_program(b)


def test_init_state_is_the_eager_model_init_bit_for_bit():
    """The compiled init gives the parameters (and BatchNorm statistics) that the
    model's init run eagerly gives, and an optimiser state of zeros at step 0, for a
    GroupNorm remote and a BatchNorm egocentric model."""
    from crjax.models import init_params

    for cfg in (tiny(), TrainConfig(task="egocentric", model={**TINY_EGO, "norm": "batch"},
                                    grad_clip=1.0)):
        state = init_state(cfg, jax.random.key(5))
        shape = (1, cfg.camera.height, cfg.camera.width, 3)
        ref = init_params(cfg.model_config(), jax.random.key(5), shape)
        ours = {"params": state.params, **({"batch_stats": state.batch_stats}
                                           if state.batch_stats else {})}
        assert jax.tree.structure(ours) == jax.tree.structure(dict(ref))
        for x, y in zip(jax.tree.leaves(ours), jax.tree.leaves(dict(ref)), strict=True):
            assert np.asarray(x).dtype == np.asarray(y).dtype
            assert np.asarray(x).tobytes() == np.asarray(y).tobytes()
        assert int(state.step) == 0
        assert all(not np.asarray(x).any() for x in jax.tree.leaves(state.opt_state))


@pytest.mark.parametrize("loss", ["classification", "regression_l1"])
def test_one_egocentric_step(walks, data_dir, loss):
    cfg = TrainConfig(task="egocentric", loss=loss, model=TINY_EGO, steps=4, batch_frames=4)
    ego = load_walk_data(data_dir, "train", cfg)
    batch = make_batch_fn(cfg)(ego, step_key(0, 0))
    assert batch["image"].shape == (4, 32, 32, 3)
    assert set(np.asarray(batch["action"]).tolist()) <= {0, 1, 2}
    state = init_state(cfg, jax.random.key(0))
    state, m = make_train_step(cfg)(state, batch)
    assert np.isfinite(float(m["loss"])) and float(m["count"]) == 4


def test_tiny_batch_overfits_and_traces_once(walks):
    cfg = tiny(steps=150, lr_init=3e-3, lr_peak=3e-3, lr_end=3e-3,
               model={**TINY_MODEL, "base_width": 8, "fpn_dim": 16, "mlp": [32, 32]})
    batch = make_batch_fn(cfg, train=False)(walks, step_key(0, 0))
    state = init_state(cfg, jax.random.key(0))
    step = make_train_step(cfg)
    program = train_program(cfg)
    state, m = step(state, batch)
    losses, traces = [float(m["loss"])], program._cache_size()
    for _ in range(149):
        state, m = step(state, batch)
        losses.append(float(m["loss"]))
    assert losses[0] > 1.0
    assert losses[-1] < 0.3 * losses[0], (losses[0], losses[-1])
    assert program._cache_size() == traces  # one compilation for 150 calls


# ------------------------------------------------------------------ the loop
def _params(state):
    return jax.tree.map(np.asarray, jax.device_get(state.params))


def test_step_metrics_fetch_in_order_and_time_laps():
    m = StepMetrics()
    assert m.fetch() == []
    m.add(1, {"loss": jax.numpy.float32(1.5)})
    m.add(2, {"loss": jax.numpy.float32(2.5)})
    m.wait_for({"x": jax.numpy.zeros(3)})
    got = m.fetch()
    assert [s for s, _ in got] == [1, 2] and [float(x["loss"]) for _, x in got] == [1.5, 2.5]
    assert isinstance(got[0][1]["loss"], np.ndarray | np.generic)  # on the host
    assert m.fetch() == []
    steps, seconds, wait = m.lap()
    assert steps == 2 and seconds >= wait >= 0
    assert m.lap()[0] == 0


def test_resume_equals_uninterrupted_and_checkpoints_round_trip(data_dir, tmp_path,
                                                                monkeypatch):
    cfg = tiny()
    fetched = []  # the steps whose metrics each fetch brought to the host
    fetch = StepMetrics.fetch

    def counted(self):
        out = fetch(self)
        fetched.append([s for s, _ in out])
        return out

    monkeypatch.setattr(StepMetrics, "fetch", counted)
    full = train_and_evaluate(cfg, data_dir, tmp_path / "full", progress=False,
                              tensorboard=False)
    monkeypatch.undo()
    # once per log line (every 2 steps, and the last), checkpoint (3) or evaluation
    assert [f for f in fetched if f] == [[1, 2], [3], [4], [5, 6]]
    part = train_and_evaluate(cfg, data_dir, tmp_path / "part", progress=False,
                              stop_after=3, tensorboard=False)
    assert int(part["state"].step) == 3 and "val" not in part
    steps = sorted(int(p.name) for p in (tmp_path / "part" / CKPT_DIR).iterdir()
                   if p.name.isdigit())
    assert steps == [3]
    # the log of a killed run's extra steps is dropped on resume
    with open(tmp_path / "part" / METRICS_FILE, "a") as f:
        f.write(json.dumps({"step": 5, "kind": "train", "loss": 9.0}) + "\n")
    resumed = train_and_evaluate(cfg, data_dir, tmp_path / "part", progress=False,
                                 tensorboard=False)
    assert int(resumed["state"].step) == cfg.steps
    a, b = _params(full["state"]), _params(resumed["state"])
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        np.testing.assert_array_equal(x, y)
    assert resumed["val"] == full["val"]
    recs = [json.loads(line)
            for line in (tmp_path / "part" / METRICS_FILE).read_text().splitlines()]
    assert [r["step"] for r in recs if r["kind"] == "train"] == [2, 3, 4, 6]
    # round trip: a finished run restores its last checkpoint bit for bit, and running
    # it again evaluates nothing and rewrites none of its records
    records = {p: (tmp_path / "full" / p).read_bytes() for p in ("final.json", METRICS_FILE)}
    again = train_and_evaluate(cfg, data_dir, tmp_path / "full", progress=False,
                               tensorboard=False)
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(_params(again["state"])), strict=True):
        np.testing.assert_array_equal(x, y)
    assert again["already_trained"] and again["val"] == full["val"]
    assert again["train_seconds"] == full["train_seconds"] > 0
    assert {p: (tmp_path / "full" / p).read_bytes() for p in records} == records
    assert list((tmp_path / "full").glob("events.out.tfevents.*")) == []


def test_refuses_other_runs_and_bad_checkpoints(data_dir, tmp_path):
    # configs that differ only where the compiled programs do not (the persistent
    # compilation cache serves the other tests' tiny() programs)
    cfg, other_cfg = tiny(), tiny(log_every=3)
    wd = tmp_path / "run"
    train_and_evaluate(cfg, data_dir, wd, progress=False, stop_after=3)
    assert list(wd.glob("events.out.tfevents.*"))  # TensorBoard scalars were written
    with pytest.raises(TrainError, match="different training run"):
        train_and_evaluate(other_cfg, data_dir, wd, progress=False)
    other = tmp_path / "junk"
    other.mkdir()
    (other / "x.txt").write_text("x")
    with pytest.raises(TrainError, match="not empty"):
        train_and_evaluate(cfg, data_dir, other, progress=False)
    # corrupt the checkpoint's arrays
    ck = wd / CKPT_DIR / "3" / "state"
    for p in ck.rglob("*"):
        if p.is_file() and p.stat().st_size > 0 and "METADATA" not in p.name:
            p.write_bytes(b"garbage")
    with pytest.raises(TrainError, match="corrupt"):
        train_and_evaluate(cfg, data_dir, wd, progress=False)
    # --force starts over
    out = train_and_evaluate(other_cfg, data_dir, wd, progress=False, force=True,
                             tensorboard=False)
    assert int(out["state"].step) == other_cfg.steps


def _edit_records(wd, edit) -> int:
    """Apply `edit` to the model config of every run record in `wd` (config.json and
    each checkpoint's); returns how many were edited."""
    files = [wd / "config.json", *sorted(wd.glob(f"{CKPT_DIR}/*/record/metadata"))]
    for f in files:
        rec = json.loads(f.read_text())
        edit(rec["config"]["model"])
        f.write_text(json.dumps(rec))
    return len(files)


def test_a_run_begun_before_a_config_field_existed_resumes(data_dir, tmp_path):
    """Records written before `ModelConfig.sensor` existed (as a run begun on an older
    crjax has them) are the same run when the field's default is what it did; a record
    whose value differs is another run."""
    cfg = tiny()
    wd = tmp_path / "old"
    train_and_evaluate(cfg, data_dir, wd, progress=False, stop_after=3, tensorboard=False)
    assert _edit_records(wd, lambda m: m.pop("sensor")) == 2
    out = train_and_evaluate(cfg, data_dir, wd, progress=False, tensorboard=False)
    assert int(out["state"].step) == cfg.steps
    assert json.loads((wd / "config.json").read_text())["config"]["model"]["sensor"] == "rgb"
    other = tmp_path / "other"
    train_and_evaluate(cfg, data_dir, other, progress=False, stop_after=3, tensorboard=False)
    _edit_records(other, lambda m: m.update(sensor="echo"))
    with pytest.raises(TrainError, match="different training run"):
        train_and_evaluate(cfg, data_dir, other, progress=False, tensorboard=False)


def test_non_finite_loss_stops_and_keeps_last_good_checkpoint(data_dir, tmp_path):
    # metrics are checked where they are fetched (here every 2 steps): a blow-up between
    # two fetches is found at the next, before it logs or saves anything
    cfg = tiny(steps=40, lr_init=1e6, lr_peak=1e6, lr_end=1e6, checkpoint_every=2)
    wd = tmp_path / "nan"
    with pytest.raises(TrainError, match=r"non-finite .* at step (\d+)") as e:
        train_and_evaluate(cfg, data_dir, wd, progress=False, tensorboard=False)
    bad = int(re.search(r"at step (\d+)", str(e.value)).group(1))
    saved = sorted(int(p.name) for p in (wd / CKPT_DIR).iterdir() if p.name.isdigit())
    assert saved, "the good steps before the blow-up were checkpointed"
    assert saved[-1] == 2 * ((bad - 1) // 2)  # the last checkpoint before the bad step
    logged = [json.loads(x)["step"] for x in (wd / METRICS_FILE).read_text().splitlines()]
    assert logged == list(range(2, bad, 2))
    from crjax.train.loop import checkpoint_manager, restore_checkpoint, run_record

    mngr = checkpoint_manager(wd, cfg)
    state = restore_checkpoint(mngr, cfg, run_record(cfg, data_dir), saved[-1])
    mngr.close()
    finite = [bool(np.all(np.isfinite(x))) for x in jax.tree.leaves(state.params)]
    assert all(finite)


def test_cli_train_trains_resumes_and_reports(data_dir, tmp_path, capsys):
    from crjax.cli import main

    cfg_file = tmp_path / "tiny.json"
    cfg_file.write_text(json.dumps(tiny().to_dict()))
    wd = tmp_path / "cli"
    argv = ["train", "--config", str(cfg_file), "--data", str(data_dir), "--workdir", str(wd),
            "--no-progress"]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "trained 6 steps" in out and "label-frequency prior" in out
    final = json.loads((wd / "final.json").read_text())
    assert final["step"] == 6 and final["val"]["samples"] > 0
    assert main(argv) == 0  # a finished run: its summary, nothing trained or evaluated again
    assert "already trained: trained 6 steps" in capsys.readouterr().out
    assert json.loads((wd / "final.json").read_text()) == final
    # a different config in the same workdir is refused with one error line
    assert main(argv + ["--steps", "5"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error:") and "different training run" in err[0]
    cfg_file.write_text('{"loss": "hinge"}')
    assert main(argv) == 2
    assert "train.loss" in capsys.readouterr().err

