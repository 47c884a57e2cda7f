"""crjax.evaluate.predict (per-frame predictions for the figures) and
crjax.evaluate.topo_eval (the topography analysis) on a tiny dataset and tiny runs."""
import dataclasses
import json
import math
import shutil

import numpy as np
import pytest

from crjax.datasets import grid as G
from crjax.evaluate import calibrate, runs
from crjax.evaluate import decode as dec
from crjax.evaluate import topography as topo
from crjax.evaluate.frames import eval_frames, load_split_data
from crjax.evaluate.predict import predict_egocentric, predict_remote
from crjax.evaluate.run import evaluate_run
from crjax.evaluate.runs import CALIBRATION_FILE, EVAL_DIR, EvalError
from crjax.evaluate.topo_eval import scene_types, topography
from crjax.scene.core import distance_at, index_scene, make_scene, navigable
from helpers import eval_data, once, shared_ego_run, shared_remote_run, shared_root

EVAL = dict(frames=8, grid=16, headings=8, progress=False)
CHANCE_FRAMES = 8  # the chance baseline's train frames (256 by default): speed only
N, A = 16, 8


@pytest.fixture(scope="session")
def data_dir(tmp_path_factory):
    # the evaluation tests' dataset: two test scenes, so nearest neighbours can come
    # from another scene
    return eval_data(tmp_path_factory)


@pytest.fixture(scope="session")
def shared_run(tmp_path_factory, data_dir):
    """The tiny trained remote classification run, calibrated (read only)."""
    def make(wd):
        shutil.copytree(shared_remote_run(tmp_path_factory), wd)
        with pytest.MonkeyPatch.context() as mp:
            mp.setattr(calibrate, "CHANCE_FRAMES", CHANCE_FRAMES)
            evaluate_run(wd, data_dir, **EVAL)
    return once(shared_root(tmp_path_factory, "predict_shared"), "remote", make)


@pytest.fixture
def remote_run(shared_run, tmp_path):
    wd = tmp_path / "run"
    shutil.copytree(shared_run, wd)
    return wd


def _frames(data_dir, k=2):
    return eval_frames(load_split_data(data_dir, "test").shape, k, 0, "test")


def _df_numpy(probs, eps, K):
    """Independent decoding: the first t where max over headings of the cumulative
    probability reaches eps (K - 1 if never), times 0.25 m."""
    m = np.cumsum(probs.astype(np.float64), -1).max(-2)
    hit = m >= np.float32(eps)
    t = np.where(hit.any(-1), hit.argmax(-1), K - 1)
    return 0.25 * t


def test_df_from_distribution_hand_worked():
    """The published rule on two points with two headings and K = 4 classes, worked by
    hand. Point 0: heading 0 P = (0.05, 0.10, 0.50, 0.35), cumulative (0.05, 0.15, 0.65,
    1); heading 1 P = (0.02, 0.20, 0.30, 0.48), cumulative (0.02, 0.22, 0.52, 1); their
    maximum (0.05, 0.22, 0.65, 1). Point 1: heading 0 P = (0.30, 0.10, 0.10, 0.50),
    cumulative (0.30, 0.40, 0.50, 1); heading 1 P = (0, 0, 0.90, 0.10), cumulative (0, 0,
    0.90, 1); maximum (0.30, 0.40, 0.90, 1). DF = 0.25 m x the first t whose maximum
    reaches epsilon."""
    probs = np.array([[[0.05, 0.10, 0.50, 0.35], [0.02, 0.20, 0.30, 0.48]],
                      [[0.30, 0.10, 0.10, 0.50], [0.00, 0.00, 0.90, 0.10]]], np.float32)
    for eps, want in ((0.04, [0.0, 0.0]), (0.21, [0.25, 0.0]), (0.35, [0.5, 0.25]),
                      (0.6, [0.5, 0.5]), (0.95, [0.75, 0.75])):
        np.testing.assert_array_equal(np.asarray(dec.df_from_distribution(probs, eps)), want)
    # one epsilon per point
    np.testing.assert_array_equal(
        np.asarray(dec.df_from_distribution(probs, np.array([0.21, 0.95]))), [0.25, 0.75])
    # the draft's rule (max over headings of the point probability, no cumulative sum):
    # maxima (0.05, 0.20, 0.50, 0.48) and (0.30, 0.10, 0.90, 0.50)
    np.testing.assert_array_equal(
        np.asarray(dec.df_from_distribution(probs, 0.25, cumulative=False)), [0.5, 0.0])


# ------------------------------------------------------------------ remote
def test_predict_remote_classification(remote_run, data_dir):
    frames = _frames(data_dir)
    p = predict_remote(remote_run, data_dir, frames, grid=N, headings=A)
    cfg = runs.load_run(remote_run)[0]
    K = cfg.replay_config().num_classes
    F = len(frames)
    H, W = cfg.camera.height, cfg.camera.width
    assert p["image"].shape == (F, H, W, 3) and p["image"].dtype == np.uint8
    assert p["image"].std() > 0
    assert p["probs"].shape == (F, N, N, A, K) and p["probs"].dtype == np.float32
    np.testing.assert_allclose(p["probs"].sum(-1), 1.0, atol=1e-5)
    assert (p["probs"] >= 0).all()
    for k, shape in (("df", (F, N, N)), ("free", (F, N, N)), ("gt", (F, N, N)),
                     ("gt_free", (F, N, N)), ("covered", (N, N)), ("pixel", (N, N, 2)),
                     ("world_xy", (F, N, N, 2)), ("first_step", (F, A, N, N)),
                     ("headings", (A,))):
        assert p[k].shape == shape, (k, p[k].shape)
    np.testing.assert_allclose(p["headings"], np.asarray(dec.headings(A)))
    eps, thr = p["epsilon"], p["threshold"]
    cal = json.loads((remote_run / EVAL_DIR / CALIBRATION_FILE).read_text())
    assert eps == cal["epsilon"] and thr == cal["threshold"]
    # the DF: the published rule, recomputed here (decode's function on a hand-worked
    # distribution: test_df_from_distribution_hand_worked)
    np.testing.assert_allclose(p["df"], _df_numpy(p["probs"], eps, K), atol=1e-6)
    # Fig. 3's per-heading first steps: their minimum over headings is the DF
    cov = p["covered"]
    assert p["first_step"].min() >= 0 and p["first_step"].max() <= K - 1
    np.testing.assert_allclose((0.25 * p["first_step"].min(1))[:, cov], p["df"][:, cov])
    # the floorplan: the DF decoded with the floorplan's own epsilon, thresholded
    assert p["floorplan_epsilon"] == cal["floorplan_epsilon"]
    np.testing.assert_array_equal(p["free"], _df_numpy(p["probs"], p["floorplan_epsilon"], K) > thr)
    # ground truth and geometry: grid.frame_targets of each frame, computed here
    data = load_split_data(data_dir, "test")
    grid = G.eval_grid(N, cfg.replay_config())
    for j, (s, n, i) in enumerate(frames):
        t = G.frame_targets(index_scene(data.scenes, s), data.pose[s, n, i], cfg.camera, grid)
        np.testing.assert_allclose(p["gt"][j], np.asarray(t["gt_distance"]), atol=1e-6)
        np.testing.assert_array_equal(p["gt_free"][j], np.asarray(t["gt_free"]))
        np.testing.assert_allclose(p["world_xy"][j], np.asarray(t["world_xy"]), atol=1e-5)
        # coverage is the pose-independent one (per-pose rounding may flip edge points)
        both = cov & np.asarray(t["covered"])
        assert (cov != np.asarray(t["covered"])).sum() <= 2
        np.testing.assert_allclose(p["pixel"][both], np.asarray(t["pixel"])[both], atol=1e-3)
    np.testing.assert_array_equal(cov, np.asarray(G.project_grid(grid, cfg.camera)[2]))
    assert not (p["occluded"] & ~cov).any()
    # chunking over frames changes nothing: one frame alone gives the same output
    one = predict_remote(remote_run, data_dir, frames[1:], grid=N, headings=A)
    np.testing.assert_allclose(one["probs"][0], p["probs"][1], atol=1e-5)
    np.testing.assert_array_equal(one["image"][0], p["image"][1])


def test_predict_remote_needs_a_calibration(remote_run, data_dir):
    frames = _frames(data_dir, 1)
    calf = remote_run / EVAL_DIR / CALIBRATION_FILE
    stored = json.loads(calf.read_text())
    stored["settings"]["step"] = 999  # made for another checkpoint
    calf.write_text(json.dumps(stored))
    with pytest.raises(EvalError, match="step=999"):
        predict_remote(remote_run, data_dir, frames, grid=N, headings=A)
    calf.unlink()
    with pytest.raises(EvalError, match="no usable calibration"):
        predict_remote(remote_run, data_dir, frames, grid=N, headings=A)
    with pytest.raises(EvalError, match="frames"):
        predict_remote(remote_run, data_dir, np.array([[0, 0, 10 ** 6]]), grid=N, headings=A)


def _with_loss(monkeypatch, loss):
    real = runs.load_run

    def load(wd):
        cfg, state, record = real(wd)
        return dataclasses.replace(cfg, loss=loss), state, record

    monkeypatch.setattr(runs, "load_run", load)


def test_predict_remote_regression(remote_run, data_dir, monkeypatch):
    """A regression run (here the trained parameters decoded through the regression
    head): df and free only, with the stored threshold."""
    _with_loss(monkeypatch, "regression_l1")
    frames = _frames(data_dir)
    with pytest.raises(EvalError, match="loss"):  # calibrated for classification
        predict_remote(remote_run, data_dir, frames, grid=N, headings=A)
    # a calibration for this loss (what evaluate_run would store; the threshold set here)
    calf = remote_run / EVAL_DIR / CALIBRATION_FILE
    cal = json.loads(calf.read_text())
    cal["settings"]["loss"] = "regression_l1"
    cal.pop("epsilon")
    cal["threshold"] = 0.4375
    calf.write_text(json.dumps(cal))
    p = predict_remote(remote_run, data_dir, frames, grid=N, headings=A)
    assert p["threshold"] == 0.4375 and p["epsilon"] is None
    assert p["probs"] is None and p["first_step"] is None and p["loss"] == "regression_l1"
    assert p["steps"].shape == (2, N, N, A) and (p["steps"] >= 0).all()
    np.testing.assert_allclose(p["df"], 0.25 * p["steps"].min(-1), atol=1e-6)
    np.testing.assert_array_equal(p["free"], p["df"] > p["threshold"])
    assert p["gt"].shape == (2, N, N) and p["image"].shape[0] == 2


def test_predict_remote_free_space_decodes_as_calibrated(remote_run, data_dir, monkeypatch):
    """A free-space model (the trained run's free-space head): the floorplan is P(free) >
    threshold (or not covered), the DF the half-cell-corrected scipy distance transform
    of P(free) > df_threshold (or not covered), both thresholds from calibration.json."""
    from scipy.ndimage import distance_transform_edt

    real = runs.load_run

    def load(wd):
        cfg, state, record = real(wd)
        return dataclasses.replace(cfg, loss="free_space"), state, record

    monkeypatch.setattr(runs, "load_run", load)
    frames = _frames(data_dir)
    p = predict_remote(remote_run, data_dir, frames, grid=N, headings=A, calibrate=True)
    cal = json.loads((remote_run / EVAL_DIR / CALIBRATION_FILE).read_text())
    assert cal["settings"]["loss"] == "free_space" and p["probs"] is None
    assert p["threshold"] == cal["threshold"] and p["p_occupied"].shape == (len(frames), N, N)
    cov = p["covered"]
    pf = 1.0 - p["p_occupied"]
    np.testing.assert_array_equal(p["free"], (pf > cal["threshold"]) | ~cov)
    cell = G.grid_cell(N, runs.load_run(remote_run)[0].replay_config())
    checked = 0
    for j in range(len(frames)):
        free = (pf[j] > cal["df_threshold"]) | ~cov
        want = np.where(free, np.maximum(distance_transform_edt(free) * cell - cell / 2, 0), 0)
        if free.all():
            continue  # no blocked cell: the transform's cap, not scipy's
        np.testing.assert_allclose(p["df"][j], want, atol=1e-5)
        checked += 1
    assert checked > 0


# ------------------------------------------------------------------ egocentric
def test_predict_egocentric(data_dir, tmp_path, tmp_path_factory, monkeypatch):
    monkeypatch.setattr(calibrate, "CHANCE_FRAMES", CHANCE_FRAMES)
    wd = tmp_path / "ego"
    shutil.copytree(shared_ego_run(tmp_path_factory), wd)
    frames = _frames(data_dir, 3)
    with pytest.raises(EvalError, match="calibration"):
        predict_egocentric(wd, data_dir, frames)
    evaluate_run(wd, data_dir, **EVAL)
    p = predict_egocentric(wd, data_dir, frames)
    cfg = runs.load_run(wd)[0]
    K = cfg.replay_config().num_classes
    assert p["image"].shape == (3, 32, 32, 3) and p["image"].dtype == np.uint8
    assert p["probs"].shape == (3, 3, K) and p["df_pred"].shape == (3,) and p["gt"].shape == (3,)
    np.testing.assert_allclose(p["probs"].sum(-1), 1.0, atol=1e-5)
    np.testing.assert_allclose(p["df_pred"], _df_numpy(p["probs"], p["epsilon"], K), atol=1e-6)
    data = load_split_data(data_dir, "test")
    for j, (s, n, i) in enumerate(frames):
        gt = distance_at(index_scene(data.scenes, s), data.pose[s, n, i, :2])
        assert p["gt"][j] == pytest.approx(float(gt), abs=1e-6)
    with pytest.raises(EvalError, match="egocentric"):
        predict_remote(wd, data_dir, frames)


# ------------------------------------------------------------------ topography
def test_topography_on_the_tiny_run(shared_run, data_dir):
    F = 6  # the first test frames with covered free points in both test scenes
    r = topography(shared_run, data_dir, frames=F, points_per_frame=8, grid=N, headings=A,
                   return_points=True)
    assert r["frames"] == F and r["headings"] == A and r["kind"] == "js" and r["balanced"]
    assert len(np.unique(r["point_data"]["scene"])) == 2
    # balanced: at most max(1, 8 // 5) = 1 point per frame and scored type, none "none"
    assert 0 < r["points"] <= F * 5 and r["type_counts"]["none"] == 0
    pd = r["point_data"]
    for f in np.unique(pd["frame_index"]):
        tf = pd["types"][pd["frame_index"] == f]
        assert len(np.unique(tf)) == len(tf)
    # the stored types against the scene's geometry, computed here: the navigable cells
    # (centre at least the radius from every obstacle cell, by exact point-to-square
    # distances) and the points' map coordinates (world minus the scene's origin) give
    # the types of `location_types` (its rules: tests/test_topography.py's hand-made
    # maps); and, without it, each point's distance to the nearest non-navigable cell:
    # every typed point lies in a navigable cell; "open" means no ray meets a
    # non-navigable cell within open_radius (1.25 m; blobs of non-navigable cells are at
    # least twice the radius across, so none fits between two rays 5 degrees apart
    # nearer than 1.25 - 0.05 m); wall, hallway, corner and crowded need an obstacle
    # direction within near (0.75 m), so a non-navigable cell nearer than that.
    data = load_split_data(data_dir, "test")
    checked = set()
    for s in np.unique(pd["scene"]):
        sc = index_scene(data.scenes, int(s))
        xy = pd["world_xy"][pd["scene"] == s]
        types = pd["types"][pd["scene"] == s]
        nav, d = _navigable_and_distance(sc, xy)
        cell, origin = float(np.asarray(sc.cell)), np.asarray(sc.origin, np.float64)
        np.testing.assert_array_equal(types, topo.location_types(nav, cell, xy - origin))
        ij = np.floor((xy - origin) / cell).astype(int)
        assert nav[ij[:, 1], ij[:, 0]].all()
        for t, dist in zip(types, d, strict=True):
            name = topo.TYPE_NAMES[t]
            if name == "open":
                assert dist > 1.25 - 0.05, (name, dist)
            else:
                assert name in ("wall", "hallway", "corner", "crowded") and dist < 0.75, (
                    name, dist)
            checked.add(name)
    # (the tiny homes' rooms leave no point 1.25 m from everything: no "open" point
    # here; test_scene_types_converts_world_coordinates has one)
    assert len(checked) >= 2, checked
    u = topography(shared_run, data_dir, frames=F, points_per_frame=8, grid=N, headings=A,
                   balanced=False)
    assert not u["balanced"] and 0 < u["points"] <= F * 8
    assert sum(u["type_counts"].values()) == u["points"]
    assert sum(r["type_counts"].values()) == r["points"]
    assert set(r["type_counts"]) == set(topo.TYPE_NAMES)
    assert len(r["auroc"]) == 1 + 10 and len(r["auroc_four"]) == 1 + 6
    for name, v in list(r["auroc"].items()) + list(r["auroc_four"].items()):
        assert isinstance(v, float) and (math.isnan(v) or 0.0 <= v <= 1.0), (name, v)
        if name != "all":  # NaN exactly when a type of the pair is missing
            a, b = name.split(" vs ")
            if r["type_counts"][a] == 0 or r["type_counts"][b] == 0:
                assert math.isnan(v), name
    pd = r["point_data"]
    D = pd["D"]
    assert D.shape == (r["points"],) * 2 and (D >= 0).all() and np.allclose(D, D.T)
    np.testing.assert_allclose(pd["probs"].sum(-1), 1.0, atol=1e-5)
    assert (pd["gt"] > 0).any()
    typed = [t for t in topo.TYPE_NAMES[:5] if r["type_counts"][t] > 0]
    assert [q["label"] for q in r["queries"]] == typed
    assert r["neighbour_groups"] in ("scene", "frame")
    H, W = 64, 64
    for q in r["queries"]:
        assert q["image"].shape == (H, W, 3) and q["probs"].shape == (A, 11)
        assert len(q["neighbours"]) == r["k"] >= 1
        divs = [nb["divergence"] for nb in q["neighbours"]]
        assert divs == sorted(divs) and min(divs) >= 0
        for it in [q] + q["neighbours"]:
            x, y = it["pixel"]
            assert 0 <= x <= W and 0 <= y <= H
            assert it["label"] in topo.TYPE_NAMES
        for nb in q["neighbours"]:
            key = "scene" if r["neighbour_groups"] == "scene" else "frame"
            assert not np.array_equal(nb[key], q[key])
    # plain numbers: JSON-able apart from the query list
    json.dumps({k: v for k, v in r.items() if k not in ("queries", "point_data")})
    # drawing Fig. 6 from it works
    if r["queries"]:
        from crjax.report.figures import fig6_neighbours
        fig6_neighbours(r["queries"], shared_run.parent / "fig6_test.png")


def _navigable_and_distance(scene, xy, radius=0.18):
    """(navigable (H, W): cell centres at least `radius` from every obstacle cell, and
    the distance (N,) from points xy (N, 2) world m to the nearest non-navigable cell),
    both by exact point-to-square distances (tests/reference_walk.py, tests/helpers.py)."""
    import reference_walk as R
    from helpers import exact_clearance

    a = R.scene_arrays(scene)
    h, w = a["height"].shape
    occ = a["height"] > a["floor_clearance"]
    floor = R.Floor(a["height"], a["cell"], a["origin"], a["floor_clearance"])
    iy, ix = np.nonzero(~occ)
    centres = a["origin"] + (np.c_[ix, iy] + 0.5) * a["cell"]
    nav = np.zeros((h, w), bool)
    nav[iy, ix] = floor.clearance(centres, reach=radius + 0.01) >= radius
    window = int(np.ceil(1.3 / a["cell"]))
    d = exact_clearance(np.where(nav, 0.0, 1.0), a["cell"], a["origin"], xy, clearance=0.5,
                        window=window)
    return nav, d


def test_scene_types_converts_world_coordinates():
    """A 4 m x 4 m room whose grid starts at world (3, -2): a point 0.35 m from the west
    wall is 'wall', the centre 'open', a point 0.35 m from two walls 'corner'; the raw
    world coordinates (without the origin) give other types."""
    h = np.zeros((80, 80))
    scene = make_scene(h, origin=(3.0, -2.0))  # the border ring is sealed (walls)
    ox, oy = 3.0, -2.0
    assert np.allclose(np.asarray(scene.origin), (ox, oy))
    pts = np.array([[ox + 0.05 + 0.35, oy + 2.0], [ox + 2.0, oy + 2.0],
                    [ox + 0.4, oy + 0.4]])
    t = scene_types(scene, pts)
    assert [topo.TYPE_NAMES[x] for x in t] == ["wall", "open", "corner"]
    raw = topo.location_types(np.asarray(navigable(scene)), 0.05, pts)
    assert list(raw) != list(t)
    # the same room shifted elsewhere: the same types
    other = make_scene(h, origin=(-7.5, 11.0))
    t2 = scene_types(other, pts - np.array([ox, oy]) + np.array([-7.5, 11.0]))
    np.testing.assert_array_equal(t, t2)


# ------------------------------------------------------------------ error breakdown
def test_point_classes_and_parts_hand_worked():
    from crjax.evaluate.breakdown import class_parts, point_classes

    gt_free = np.array([[[False, True], [True, True]]])
    occluded = np.array([[[True, False], [True, False]]])
    covered = np.array([[True, True], [True, False]])     # the last point is outside
    c = point_classes(gt_free, occluded, covered)
    assert [c[k].sum() for k in ("occupied", "visible free", "occluded free")] == [1, 1, 1]
    assert c["occupied"][0, 0, 0] and c["visible free"][0, 0, 1] and c["occluded free"][0, 1, 0]
    gt = np.array([[[0.0, 0.5], [1.0, 2.0]]])
    pred = np.array([[[0.3, 0.5], [0.4, 9.0]]])            # errors 0.3, 0, 0.6 (and 7 outside)
    r = class_parts(pred, gt, c)
    assert r["parts"] == pytest.approx({"occupied": 0.1, "visible free": 0.0,
                                        "occluded free": 0.2})
    assert r["mae"] == pytest.approx(0.3)


def test_error_breakdown_of_the_tiny_run(remote_run, data_dir, capsys):
    from crjax import cli
    from crjax.evaluate.breakdown import CLASSES, error_breakdown

    res = error_breakdown(remote_run, data_dir, frames=8, grid=N, headings=A)
    assert [r["name"] for r in res["rows"]] == ["predicting 0", "the run",
                                                "the run, occupancy known"]
    zero, own, oracle = res["rows"]
    for r in res["rows"]:
        assert r["mae"] == pytest.approx(sum(r["parts"].values()))
    cl = res["classes"]
    assert sum(cl[k]["share"] for k in CLASSES) == pytest.approx(1.0)
    assert zero["parts"]["occupied"] == 0.0 and oracle["parts"]["occupied"] == 0.0
    for k in ("visible free", "occluded free"):
        assert zero["parts"][k] == pytest.approx(cl[k]["share"] * cl[k]["gt_mean"], rel=1e-5)
    # the run's own row is evaluate_run's MAE on the same frames, grid and headings
    ev = evaluate_run(remote_run, data_dir, **EVAL)
    assert own["mae"] == pytest.approx(ev["metrics"]["mae"], rel=1e-4)
    assert own["epsilon"] == ev["calibration"]["epsilon"]
    # the oracle's epsilon is the best on val, decoded here independently
    val = predict_remote(remote_run, data_dir, eval_frames(
        load_split_data(data_dir, "val").shape, 8, 0, "val"), split="val",
        grid=N, headings=A)
    K = val["probs"].shape[-1]
    cov = np.broadcast_to(val["covered"], val["gt"].shape)

    def val_mae(eps):
        df = np.where(val["gt_free"], _df_numpy(val["probs"], eps, K), 0.0)
        return np.abs(df - val["gt"])[cov].mean()

    assert val_mae(oracle["epsilon"]) <= min(val_mae(e) for e in calibrate.EPS_CANDIDATES) + 1e-9
    # the AUROCs, against scipy's Mann-Whitney U on predictions made here
    from scipy.stats import mannwhitneyu

    t = predict_remote(remote_run, data_dir, _frames(data_dir, 8), grid=N, headings=A)
    pts = np.broadcast_to(t["covered"], t["gt"].shape)
    free = t["gt_free"][pts]
    steps = (t["probs"] * np.arange(K)).sum(-1).mean(-1)[pts]
    vis = (~t["occluded"])[pts].astype(float)
    for name, s in (("the run", steps), ("visible in the frame", vis)):
        u = mannwhitneyu(s[free], s[~free]).statistic / (free.sum() * (~free).sum())
        # (abs: float32 against float64 expected steps may order near-ties differently)
        assert res["free_auroc"][name] == pytest.approx(u, abs=1e-4), name
    # the command prints the table and writes the result
    assert cli.main(["breakdown", "--workdir", str(remote_run), "--data", str(data_dir),
                     "--frames", "8", "--grid", str(N), "--headings", str(A)]) == 0
    out = capsys.readouterr().out
    assert "| the run, occupancy known |" in out and "occluded free" in out
    stored = json.loads((remote_run / EVAL_DIR / "breakdown_test.json").read_text())
    assert stored["rows"][1]["mae"] == pytest.approx(own["mae"])
    assert cli.main(["breakdown", "--workdir", str(remote_run), "--data", str(data_dir),
                     "--split", "dev"]) == 2
    assert "unknown split 'dev'" in capsys.readouterr().err
    with pytest.raises(EvalError, match="frames must be a positive integer"):
        error_breakdown(remote_run, data_dir, frames=0)
