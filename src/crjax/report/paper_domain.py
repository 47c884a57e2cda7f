"""The paper report's optional cross-domain column (`crjax paper OUT --other-test DATA`):
every Table 1 run scored on the test split of another dataset (scenes of your own, other
homes), with its decoding choices and chance constant made on its own training data
(`evaluate.domain`), beside predicting 0, the chance constant, calling everything free
and the simulated depthmap on the same frames of DATA.

Results: each run's `eval/test_metrics@<DATA's name>_choices@<its data's name>.json`,
the depthmap's `report/depthmap_metrics@<DATA's name>.json`; all reused when current.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

from crjax.evaluate import domain


def _current(f: Path, fingerprint: str, frames: int, grid: int,
             model: bool = True) -> dict | None:
    """The result in `f` if it was made on this dataset, frames and grid (and, for a
    model, under the current calibration rules)."""
    from crjax.evaluate.run import current_result

    if not f.is_file():
        return None
    old = json.loads(f.read_text())
    if model:  # the frames and grid too (`current_result`)
        ok = current_result(old, frames, grid)
    else:  # the depthmap has no calibration rules to be current with
        ok = old.get("frames") == frames and old.get("grid", grid) == grid
    return old if ok and old.get("dataset_fingerprint") == fingerprint else None


def result_file(out: Path, run, data: dict, other: Path) -> Path:
    """Where `run`'s result on `other` is filed."""
    name = f"test_metrics{domain.suffix(other, data[run.data])}.json"
    return out / "runs" / run.name / "eval" / name


def depthmap_file(out: Path, other: Path) -> Path:
    return out / "report" / f"depthmap_metrics@{domain.tag(other)}.json"


def check(other: Path) -> None:
    """Refuse a DATA without test scenes before anything runs."""
    from crjax.datasets.dataset import DatasetError, load_manifest

    m = load_manifest(other)
    if (m.get("splits", {}).get("test") or {}).get("num_scenes", 0) < 1:
        raise DatasetError(f"{other} has no test scenes to score the runs on "
                           "(--other-test needs a dataset with a test split)")


def stage(out: Path, runs, res: dict, data: dict, other: Path, frames: int, grid: int,
          camera, replay, progress: bool, say) -> dict:
    """{run name: result on other's test split} for the runs of `runs` that have an
    in-domain result in `res`, plus "depthmap"."""
    from crjax.datasets.dataset import load_manifest
    from crjax.evaluate.depthmap import evaluate_depthmap
    from crjax.evaluate.run import evaluate_run

    fp = load_manifest(other)["fingerprint"]
    nf = test_frames(other, frames)
    got = {}
    for r in runs:
        if r.name not in res:
            continue
        f = result_file(out, r, data, other)
        got[r.name] = _current(f, fp, nf, grid)
        if got[r.name] is None:
            say(f"evaluate {r.name} on {other} (choices from {data[r.data]})")
            got[r.name] = evaluate_run(out / "runs" / r.name, other, frames=frames, grid=grid,
                                       progress=progress, calibration_data=data[r.data])
    f = depthmap_file(out, other)
    got["depthmap"] = _current(f, fp, nf, grid, model=False)
    if got["depthmap"] is None:
        say(f"evaluate the simulated-depthmap baseline on {other}")
        got["depthmap"] = evaluate_depthmap(other, camera=camera, replay=replay, frames=frames,
                                            grid=grid, out=f, progress=progress,
                                            chance_data=data["noise"])
    return got


def test_frames(data_dir: Path, frames: int) -> int:
    """The number of test frames `evaluate_run(frames=frames)` scores on this dataset."""
    from crjax.datasets.dataset import load_manifest

    m = load_manifest(data_dir)
    total = m["splits"]["test"]["num_scenes"] * m["walks_per_scene"] * m["steps"]
    return min(int(frames), int(total))


def collect(out: Path, runs, data: dict, other: Path) -> dict:
    """The results on `other` that exist (a report of a partial run)."""
    got = {}
    for r in runs:
        f = result_file(out, r, data, other)
        if f.is_file():
            got[r.name] = json.loads(f.read_text())
    if depthmap_file(out, other).is_file():
        got["depthmap"] = json.loads(depthmap_file(out, other).read_text())
    return got


def _metric(r: dict | None, k: str):
    v = None if r is None else r.get("metrics", r).get(k)
    return None if v is None or (isinstance(v, float) and not math.isfinite(v)) else float(v)


def values(got: dict, name: str) -> dict:
    """{"other_mae", "other_iou"} of one Table 1 row."""
    return {"other_mae": _metric(got.get(name), "mae"), "other_iou": _metric(got.get(name), "iou")}


def report_lines(got: dict, other: Path) -> list[str]:
    """The paragraph under Table 1: what DATA is and its trivial baselines."""
    from crjax.datasets.dataset import load_manifest

    cls = got.get("cls")
    if not got or cls is None:
        return []
    m = load_manifest(other)
    test = m["splits"]["test"]
    own = len(test.get("scenes", []))
    what = (f"{test['num_scenes']} test scenes, {own} of them imported" if own
            else f"{test['num_scenes']} test scenes of procedural homes "
                 f"{m.get('homes')!r}")
    fmt = lambda v: "-" if v is None else f"{v:.3f}"  # noqa: E731
    zero = (cls.get("zero") or {}).get("mae")
    chance = (cls.get("chance") or {}).get("mae")
    free = (cls.get("all_free") or {}).get("iou")
    return [f"Columns 'on {domain.tag(other)}': the same runs scored on the test split of "
            f"{other} ({what}; {cls.get('frames')} frames), each with the decoding choices "
            "and chance constant of its own training data, so nothing of that dataset's "
            "labels is seen. There predicting DF = 0 gives MAE "
            f"{fmt(zero)} m, the main run's chance constant {fmt(chance)} m, and calling "
            f"every covered point free floor IoU {fmt(free)}.", ""]
