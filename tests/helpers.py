"""Independent geometry for tests: exact point-to-obstacle distances by brute force."""
import numpy as np


def exact_clearance(height, cell, origin, xy, clearance=0.05, window=6):
    """Exact distance (m) from points xy (N, 2) to the union of obstacle cells (squares),
    by brute force over a window of cells around each point (distances beyond
    `window` cells are reported as >= window * cell)."""
    height = np.asarray(height)
    obst = height > clearance
    h, w = obst.shape
    xy = np.asarray(xy, np.float64)
    rel = (xy - np.asarray(origin, np.float64)) / cell
    ix0 = np.floor(rel[:, 0]).astype(int)
    iy0 = np.floor(rel[:, 1]).astype(int)
    best = np.full(len(xy), window * cell, np.float64)
    for dy in range(-window, window + 1):
        for dx in range(-window, window + 1):
            ix, iy = ix0 + dx, iy0 + dy
            inside = (ix >= 0) & (ix < w) & (iy >= 0) & (iy < h)
            occ = ~inside  # outside the grid counts as occupied
            occ[inside] = obst[iy[inside], ix[inside]]
            k = np.flatnonzero(occ)  # only the points with this neighbour occupied
            # point-to-square distance
            x0 = origin[0] + ix[k] * cell
            y0 = origin[1] + iy[k] * cell
            px, py = xy[k, 0], xy[k, 1]
            ddx = np.maximum(np.maximum(x0 - px, 0), px - (x0 + cell))
            ddy = np.maximum(np.maximum(y0 - py, 0), py - (y0 + cell))
            best[k] = np.minimum(best[k], np.hypot(ddx, ddy))
    return best


def room_scene_arrays(n=64, cell=0.05):
    """A hand-made room: outer walls, a full-height shelf, a low table, a thin pillar."""
    h = np.zeros((n, n), np.float32)
    h[:2, :] = h[-2:, :] = h[:, :2] = h[:, -2:] = 2.6
    h[10:14, 20:40] = 2.6      # shelf
    h[35:45, 35:50] = 0.5      # low table
    h[25, 10] = 1.0            # thin pillar (one cell)
    h[50:52, 8:30] = 2.6       # a wall stub
    return h


# ------------------------------------------------------------------ shared fixtures
import contextlib  # noqa: E402
import fcntl  # noqa: E402
import os  # noqa: E402


@contextlib.contextmanager
def locked(path):
    """An exclusive file lock (pytest-xdist workers build shared fixtures once)."""
    with open(path, "a") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def shared_root(tmp_path_factory, name):
    """A directory all xdist workers of this pytest session share."""
    base = tmp_path_factory.getbasetemp()
    root = (base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base) / name
    root.mkdir(exist_ok=True)
    return root


def once(root, name, make):
    """root/name, made by `make(path)` by the first worker that gets here."""
    out, done = root / name, root / f"{name}.done"
    with locked(root / f"{name}.lock"):
        if not done.exists():
            make(out)
            done.touch()
    return out


def make_eval_dataset(out):
    """The tiny dataset the evaluation tests share: 3/1/2 scenes of 96 x 96 cells (two test
    scenes, so nearest neighbours can come from another scene), 2 walks of 120 steps."""
    from crjax.config import WalkConfig
    from crjax.datasets import dataset

    dataset.generate(out, splits={"train": 3, "val": 1, "test": 2}, grid=(96, 96),
                     config=WalkConfig(steps=120, walks_per_scene=2), progress=False,
                     force=True)


TINY_MODEL = {"base_width": 4, "stage_sizes": [1, 1, 1, 1], "fpn_dim": 8, "mlp": [16, 16]}
TINY_EGO = {"kind": "egocentric", "base_width": 4, "stage_sizes": [1, 1]}


def tiny(**kw):
    """The tiny run config of the training and evaluation tests (one set of shapes and one
    schedule: the compilation cache serves them all)."""
    from crjax.train import TrainConfig

    base = dict(model=TINY_MODEL, steps=6, batch_frames=4, points_per_frame=8,
                checkpoint_every=6, eval_every=100, log_every=1, val_frames=4)
    base.update(kw)
    return TrainConfig(**base)


def eval_data(tmp_path_factory):
    """The shared evaluation dataset (`make_eval_dataset`), made once per session."""
    return once(shared_root(tmp_path_factory, "eval_run_shared"), "ds", make_eval_dataset)


def _trained(tmp_path_factory, name, config):
    from crjax.train import train_and_evaluate

    data = eval_data(tmp_path_factory)
    return once(shared_root(tmp_path_factory, "eval_run_shared"), name,
                lambda wd: train_and_evaluate(config, data, wd, progress=False,
                                              tensorboard=False, force=True))


def shared_remote_run(tmp_path_factory):
    """The tiny remote classification run on the shared dataset, trained once, not
    evaluated (read only: copy it to modify it)."""
    return _trained(tmp_path_factory, "remote", tiny())


def shared_ego_run(tmp_path_factory):
    """The tiny egocentric classification run on the shared dataset (read only)."""
    return _trained(tmp_path_factory, "ego", tiny(task="egocentric", model=TINY_EGO))
