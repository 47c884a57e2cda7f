"""`make paper` / `crjax paper OUT`: the whole reduced-scale reproduction suite.

    crjax paper OUT [--scale cpu|paper|tiny] [--homes gibson|compact] [--frames 256]

Stages, each resumable (a finished stage's outputs are kept; training resumes from its
latest checkpoint; re-running the command continues where it stopped):

1. data: three datasets of procedural homes of one preset (`--homes`, default gibson;
   360/35/35 scenes, 10 walks x 500 steps): `noise` (ANS actuation noise, the paper's
   default), `nonoise` (exact motion) and `ego` (ANS noise, +/-45 degree turns, for the
   egocentric model); then their evaluation-square statistics (`crjax.report.stats`).
2. training: every Table 1 variant that the simulator can produce (RUNS: the remote
   models, free space, supervised, and the monocular depth network of the predicted-
   depthmap baseline), from the configs of experiments/configs/<scale>/, plus the two
   egocentric models; each records its decoded validation DF MAE at every evaluation.
3. evaluation on the test split of the noisy dataset (the same frames for every
   method; ground truth comes from the scenes): `crjax.evaluate.run.evaluate_run`, and
   the analytical depthmap baseline.
4. the budget study of the main method (`crjax.report.paper_budget`), and where the main
   runs' DF error comes from (`crjax.report.paper_breakdown`).
5. tables: Table 1 and the egocentric table as Markdown and CSV, the published numbers
   beside ours, the main method's goals against the trivial baselines and the trend
   statements, each with a paired bootstrap interval over the shared test frames.
6. topography (AUROC of "same location type" from predicted P(t | alpha)), figures 2-7,
   the learning curves and the budget study (PNG).

Everything lands in OUT: data/, runs/<name>/, report/ (README.md, table1.md/.csv,
egocentric.md/.csv, stats.md/.json, topography.json, fig*.png, budget.png,
learning_curves.png, df_hist.png, timing.json).

Scales carry their evaluation grid: `cpu` uses experiments/configs/cpu (at most 4 hours
on a 2-core CPU), `paper` experiments/configs/paper (the paper's network sizes and
epochs, for a GPU), `tiny` is a smoke test (minutes, a 16 x 16 grid).
"""
from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
import time
from pathlib import Path

from crjax.report import paper_breakdown, paper_domain
from crjax.atomic import atomic_write_bytes

# published numbers (final version, Table 1 and the egocentric table)
PUBLISHED = {
    "cls_noangle": dict(mae=0.16, rmse=0.31, within=0.77, iou=0.49),
    "l1_noangle": dict(mae=0.25, rmse=0.38, within=0.66, iou=0.47),
    "cls": dict(mae=0.11, rmse=0.21, within=0.83, iou=0.47),
    "l1": dict(mae=0.13, rmse=0.24, within=0.79, iou=0.45),
    "free_space": dict(mae=0.13, rmse=0.23, within=0.82, iou=0.52),
    "cls_nonoise": dict(mae=0.10, rmse=0.20, within=0.86, iou=0.54),
    "l1_nonoise": dict(mae=0.11, rmse=0.22, within=0.83, iou=0.49),
    "supervised": dict(mae=0.08, rmse=0.19, within=0.90, iou=0.66),
    "depthmap": dict(mae=0.09, rmse=0.20, within=0.87, iou=0.57),
    "depth_pred": dict(mae=0.16, rmse=0.32, within=0.75, iou=0.27),
    "ego_cls": dict(mae=0.58, rmse=0.79, within=0.36, overestimate=0.60),
    "ego_l1": dict(mae=0.96, rmse=1.14, within=0.20, overestimate=0.90),
}
PUBLISHED_CHANCE_MAE = 0.32


@dataclasses.dataclass(frozen=True)
class Run:
    name: str
    config: str  # file in experiments/configs/<scale>/
    data: str  # dataset key
    method: str
    angle: str
    noise: str


RUNS = (  # in the order they are trained (the most telling first, for partial runs)
    Run("cls", "remote_classification.json", "noise", "Classification", "yes", "yes"),
    Run("l1", "remote_regression_l1.json", "noise", "Regression-L1", "yes", "yes"),
    Run("cls_noangle", "remote_classification_noangle.json", "noise", "Classification", "no", "yes"),
    Run("cls_nonoise", "remote_classification.json", "nonoise", "Classification", "yes", "no"),
    Run("free_space", "remote_free_space.json", "noise", "Free-Space", "no", "yes"),
    Run("supervised", "supervised.json", "nonoise", "Supervised", "-", "no"),
    Run("l1_noangle", "remote_regression_l1_noangle.json", "noise", "Regression-L1", "no", "yes"),
    Run("l1_nonoise", "remote_regression_l1.json", "nonoise", "Regression-L1", "yes", "no"),
    Run("l2", "remote_regression_l2.json", "noise", "Regression-L2", "yes", "yes"),
    Run("l2_noangle", "remote_regression_l2_noangle.json", "noise", "Regression-L2", "no", "yes"),
    Run("depth_pred", "depth_prediction.json", "nonoise", "Predicted depthmap", "-", "no"),
)
EGO_RUNS = (
    Run("ego_cls", "egocentric_classification.json", "ego", "Classification", "-", "yes"),
    Run("ego_l1", "egocentric_regression_l1.json", "ego", "Regression-L1", "-", "yes"),
)
TABLE1_ORDER = ("cls_noangle", "l1_noangle", "l2_noangle", "cls", "l1", "l2", "free_space",
                "cls_nonoise", "l1_nonoise", "supervised", "depthmap", "depth_pred")


@dataclasses.dataclass(frozen=True)
class Scale:
    """configs: the folder of experiments/configs/ the runs' configs come from (tiny
    shrinks the cpu ones); grid: the evaluation grid (n x n), which is also the
    supervised model's output size at this scale."""
    configs: str
    grid: int


SCALES = {"cpu": Scale("cpu", 64), "paper": Scale("paper", 64), "tiny": Scale("cpu", 16)}


def _configs_dir(scale: str) -> Path:
    from crjax.train.config import configs_dir

    return configs_dir() / SCALES[scale].configs


def check_scale(scale: str, grid: int | None) -> int:
    """The evaluation grid of a suite at `scale` (`grid`, default the scale's own);
    ValueError naming the mismatch, before anything is trained, if a run's model cannot
    be evaluated on it (the supervised model predicts its own out_size x out_size grid)."""
    if scale not in SCALES:
        raise ValueError(f"scale must be one of {', '.join(SCALES)} (got {scale!r})")
    n = SCALES[scale].grid if grid is None else int(grid)
    for r in RUNS + EGO_RUNS:
        cfg = load_config(r, scale)
        if cfg.task == "supervised" and cfg.model_config().out_size != n:
            size = cfg.model_config().out_size
            raise ValueError(f"the supervised model of scale {scale!r} predicts a {size} x "
                             f"{size} floorplan; evaluate the suite with grid={size} (got "
                             f"grid={n}); leave --grid out to use the scale's own")
    return n


def _data_specs(scale: str, homes: str = "gibson") -> dict:
    from crjax.config import AgentConfig, WalkConfig

    if scale == "tiny":
        kw = dict(splits={"train": 3, "val": 1, "test": 1}, grid=(96, 96), homes=homes)
        walk = dict(steps=120, walks_per_scene=2)
    else:
        kw = dict(splits={"train": 360, "val": 35, "test": 35}, homes=homes)
        walk = {}
    return {"noise": dict(kw, config=WalkConfig(**walk)),
            "nonoise": dict(kw, config=WalkConfig(agent=AgentConfig(noise="none"), **walk)),
            "ego": dict(kw, config=WalkConfig.egocentric(**walk))}


def _tiny(cfg):
    """The smoke-test version of a config: a tiny network, a few steps."""
    from crjax.train.config import TrainConfig

    d = cfg.to_dict()
    m = d["model"]
    m.update(base_width=4, stage_sizes=[1] * len(m["stage_sizes"]), fpn_dim=8, mlp=[16, 16],
             embed_dim=16, decoder_channels=8)
    if cfg.task == "supervised":
        m["out_size"] = 16
    d.update(steps=3, batch_frames=4, points_per_frame=8, checkpoint_every=3,
             eval_every=100, log_every=1, val_frames=4)
    return TrainConfig.from_dict(d)


def load_config(run: Run, scale: str):
    from crjax.train.config import TrainConfig

    cfg = TrainConfig.load(_configs_dir(scale) / run.config)
    return _tiny(cfg) if scale == "tiny" else cfg


def _json_bytes(obj) -> bytes:
    return (json.dumps(obj, indent=1, sort_keys=True, default=float) + "\n").encode()


def _say(msg: str) -> None:
    print(f"[paper {time.strftime('%H:%M:%S')}] {msg}", flush=True)


# ------------------------------------------------------------------ stages
def stage_data(out: Path, scale: str, progress: bool, homes: str = "gibson") -> dict[str, Path]:
    from crjax.datasets.dataset import DatasetError, generate, load_manifest

    paths = {}
    for key, spec in _data_specs(scale, homes).items():
        d = out / "data" / key
        if (d / "manifest.json").is_file():
            have = load_manifest(d).get("homes", "compact")
            if have != homes:
                raise DatasetError(f"{out} holds a suite on the {have!r} homes; run the "
                                   f"{homes!r} homes into another output directory")
        _say(f"data {key}")
        paths[key] = generate(d, progress=progress, **spec)
    return paths


def stage_stats(out: Path, data: dict, frames: int, progress: bool) -> dict:
    """Evaluation-square statistics (`crjax.report.stats`) of every dataset of the suite: all
    splits of the noisy dataset (the one every method is scored on), the test split of
    the others; report/stats.json, stats.md, df_hist.png. Kept once written, unless it
    lacks a statistic of `stats.FIELDS` (written by an older crjax)."""
    from crjax.report import stats

    f = out / "report" / "stats.json"
    if f.is_file():
        old = json.loads(f.read_text())
        if all(k in col for col in old.values() for k, _, _ in stats.FIELDS):
            return old
    cols = {}
    for key, d in data.items():
        s = stats.dataset_stats(d, splits=None if key == "noise" else ["test"],
                                frames=frames, progress=progress)
        cols.update({f"{key} {split}": v for split, v in s.items()})
    stats.write(cols, out / "report")
    return cols


def stage_runs(out: Path, scale: str, data: dict, runs, frames: int, grid: int,
               progress: bool, timing: dict, save_timing) -> dict:
    """Train (or resume) and evaluate each run in turn, so partial results accumulate."""
    from crjax.evaluate.run import current_result, evaluate_run, val_probe
    from crjax.train import train_and_evaluate

    res = {}
    for r in runs:
        wd = out / "runs" / r.name
        if not (wd / "final.json").is_file():
            _say(f"train {r.name} ({r.config} on {r.data})")
            t0 = time.perf_counter()
            cfg = load_config(r, scale)
            train_and_evaluate(cfg, data[r.data], wd, progress=progress,
                               probe=val_probe(cfg, data[r.data]))
            timing[f"train {r.name}"] = timing.get(f"train {r.name}", 0.0) + time.perf_counter() - t0
            save_timing()
        f = wd / "eval" / "test_metrics.json"
        test_data = data["ego"] if r.data == "ego" else data["noise"]
        if f.is_file():
            old = json.loads(f.read_text())
            if current_result(old, paper_domain.test_frames(test_data, frames), grid):
                res[r.name] = old
                continue
            _say(f"{r.name}: its evaluation predates the current calibration rules or was "
                 "made on other frames or another grid; redoing it")
        _say(f"evaluate {r.name}")
        t0 = time.perf_counter()
        res[r.name] = evaluate_run(wd, test_data, frames=frames, grid=grid, progress=progress,
                                   calibration_data=test_data)  # noise-free runs: its choices
        timing[f"eval {r.name}"] = time.perf_counter() - t0
        save_timing()
    return res


def collect(out: Path) -> dict:
    """The evaluation results that exist so far (for a report of a partial run)."""
    res = {}
    for r in RUNS + EGO_RUNS:
        f = out / "runs" / r.name / "eval" / "test_metrics.json"
        if f.is_file():
            res[r.name] = json.loads(f.read_text())
    f = out / "report" / "depthmap_metrics.json"
    if f.is_file():
        res["depthmap"] = json.loads(f.read_text())
    return res


def stage_depthmap(out: Path, scale: str, data: dict, frames: int, grid: int,
                   progress: bool) -> dict:
    from crjax.evaluate.depthmap import evaluate_depthmap

    f = out / "report" / "depthmap_metrics.json"
    if f.is_file():
        return json.loads(f.read_text())
    _say("evaluate the simulated-depthmap baseline")
    cfg = load_config(RUNS[0], scale)  # the remote camera and square (cls)
    return evaluate_depthmap(data["noise"], camera=cfg.camera, replay=cfg.replay_config(),
                             frames=frames, grid=grid, out=f, progress=progress)


# ------------------------------------------------------------------ tables
def _get(r: dict | None, k: str):
    if r is None:
        return None
    m = r.get("metrics", r)
    v = m.get(k)
    return None if v is None or (isinstance(v, float) and not math.isfinite(v)) else float(v)


def _f(v, d=2) -> str:
    return "-" if v is None else f"{v:.{d}f}"


def table1(results: dict, other: dict | None = None,
           other_name: str | None = None) -> tuple[str, str, list[dict]]:
    """Table 1 as Markdown, CSV and rows; other: the runs' results on another dataset's
    test split (`paper_domain`), two more columns named after it."""
    rows = []
    meta = {r.name: r for r in RUNS}
    for name in TABLE1_ORDER:
        r = results.get(name)
        run = meta.get(name)
        method = run.method if run else "Simulated depthmap"
        angle = run.angle if run else "-"
        noise = run.noise if run else "no"
        pub = PUBLISHED.get(name, {})
        rows.append({"row": name, "method": method, "angle": angle, "noise": noise,
                     **{k: _get(r, k) for k in ("mae", "rmse", "within", "iou")},
                     "overestimate": _get(r, "overestimate"),
                     "occluded_free_mae": _get((r or {}).get("occluded_free"), "mae"),
                     **{f"paper_{k}": pub.get(k) for k in ("mae", "rmse", "within", "iou")},
                     **(paper_domain.values(other, name) if other is not None else {})})
    head = ("| method | angle | noise | MAE | RMSE | % <= 0.25 m | floor IoU | over | "
            "occl.+free MAE | paper MAE | paper RMSE | paper % | paper IoU |")
    if other is not None:
        head += f" MAE on {other_name} | IoU on {other_name} |"
    lines = [head, "|" + "---|" * (13 + 2 * (other is not None))]
    for x in rows:
        cells = [x["method"], x["angle"], x["noise"], _f(x["mae"]), _f(x["rmse"]),
                 _f(x["within"]), _f(x["iou"]), _f(x["overestimate"]),
                 _f(x["occluded_free_mae"]), _f(x["paper_mae"]), _f(x["paper_rmse"]),
                 _f(x["paper_within"]), _f(x["paper_iou"])]
        if other is not None:
            cells += [_f(x["other_mae"]), _f(x["other_iou"])]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines), _csv(rows), rows


def ego_table(results: dict) -> tuple[str, str, list[dict]]:
    rows = []
    for r in EGO_RUNS:
        x = results.get(r.name)
        pub = PUBLISHED[r.name]
        rows.append({"row": r.name, "method": r.method,
                     **{k: _get(x, k) for k in ("mae", "rmse", "within", "overestimate")},
                     **{f"paper_{k}": pub.get(k) for k in ("mae", "rmse", "within",
                                                           "overestimate")}})
    lines = ["| method | MAE | RMSE | % <= 0.25 m | overestimates | paper MAE | paper RMSE | "
             "paper % <= t | paper overestimates |", "|" + "---|" * 9]
    for x in rows:
        lines.append("| " + " | ".join([x["method"], _f(x["mae"]), _f(x["rmse"]),
                                        _f(x["within"]), _f(x["overestimate"]),
                                        _f(x["paper_mae"]), _f(x["paper_rmse"]),
                                        _f(x["paper_within"]), _f(x["paper_overestimate"])])
                     + " |")
    return "\n".join(lines), _csv(rows), rows


def _csv(rows: list[dict]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0].keys()))
    w.writeheader()
    for r in rows:
        w.writerow({k: ("" if v is None else v) for k, v in r.items()})
    return buf.getvalue()


def _reference(res: dict, key: str, field: str):
    """`field` of the reference `key` ('chance', 'zero', 'all_free') of the first result
    in `res` that has one (the Table 1 runs come first and share their test frames), or
    None."""
    return next((r[key].get(field) for r in res.values() if isinstance(r, dict) and r.get(key)),
                None)


def _mae(res: dict, name: str):
    return _get(res.get(name), "mae")


def compare(res: dict, a: str, b: str, op: str = "<") -> str:
    """The verdict on "MAE of `a` {op} MAE of `b`" ('<': a is better; '<=': a is at
    least as good), with the paired bootstrap interval of the difference over the shared
    test frames (`metrics.paired_bootstrap_mae`) when both results carry per-frame sums:
    'holds' / 'does NOT hold', and whether the 95 % interval excludes 0."""
    from crjax.evaluate.metrics import paired_bootstrap_mae

    ma, mb = _mae(res, a), _mae(res, b)
    if ma is None or mb is None:
        return "not measured"
    verdict = "holds" if (ma < mb if op == "<" else ma <= mb) else "does NOT hold"
    pa, pb = (res[a].get("per_frame"), res[b].get("per_frame"))
    same = (pa and pb and len(pa["count"]) == len(pb["count"])
            and res[a].get("frames") == res[b].get("frames")
            and res[a].get("seed") == res[b].get("seed"))
    if not same:
        return verdict + " (no per-frame errors for an interval)"
    ci = paired_bootstrap_mae(pa["abs_err"], pa["count"], pb["abs_err"], pb["count"])
    sig = ci["hi"] < 0 or ci["lo"] > 0
    return (f"{verdict} (difference {ci['diff']:+.3f} m, 95 % interval [{ci['lo']:+.3f}, "
            f"{ci['hi']:+.3f}] over {ci['frames']} frames: "
            f"{'significant' if sig else 'within the noise'})")


GOALS = {"chance": 0.5, "zero": 0.8, "iou_gain": 0.10}
TOPO_GOAL = 0.65
"""What the main method must reach (issue 10): DF MAE at most 0.5 x chance and 0.8 x
all-zero, floor IoU at least the all-free IoU + 0.10."""


def _interval(ci: dict, key: str) -> str:
    return (f"{ci[key]:+.3f}" if key == "diff" else f"{ci[key]:.3f}") + (
        f" (95 % interval [{ci['lo']:.3f}, {ci['hi']:.3f}] over {ci['frames']} frames)")


def goals(res: dict, name: str = "cls") -> list[str]:
    """The main method's goals against the trivial baselines on the same test frames,
    each with a paired bootstrap interval over frames; a goal holds when its whole
    interval is on the right side."""
    from crjax.evaluate.metrics import paired_bootstrap_mean_diff, paired_bootstrap_ratio

    pf = (res.get(name) or {}).get("per_frame") or {}
    if "zero_abs_err" not in pf:
        return [f"Goals of {name}: not measured."]
    out = []
    for key, label in (("chance", "chance (training-set mean)"), ("zero", "predicting 0")):
        ci = paired_bootstrap_ratio(pf["abs_err"], pf["count"], pf[f"{key}_abs_err"],
                                    pf["count"])
        ok = "holds" if ci["hi"] <= GOALS[key] else "does NOT hold"
        out.append(f"DF MAE of {name} / MAE of {label} = {_interval(ci, 'ratio')}; goal "
                   f"<= {GOALS[key]}: {ok}.")
    ci = paired_bootstrap_mean_diff(pf["iou"], pf["all_free_iou"])
    ok = "holds" if ci["lo"] >= GOALS["iou_gain"] else "does NOT hold"
    out.append(f"Floor IoU of {name} minus the all-free IoU (per frame) = "
               f"{_interval(ci, 'diff')}; goal >= +{GOALS['iou_gain']:.2f}: {ok}.")
    return out


def _ego_over(res: dict) -> str:
    from crjax.evaluate.metrics import paired_bootstrap_mean_diff

    a, b = ((res.get(k) or {}).get("per_frame") or {} for k in ("ego_l1", "ego_cls"))
    if "over" not in a or "over" not in b or len(a["over"]) != len(b["over"]):
        return "Egocentric regression overestimates more often than classification: not measured."
    ci = paired_bootstrap_mean_diff(a["over"], b["over"])
    ok = "holds" if ci["lo"] > 0 else "does NOT hold"
    return (f"Egocentric regression overestimates more often than classification: share "
            f"of frames overestimated, regression minus classification = "
            f"{_interval(ci, 'diff')}: {ok} (the paper: about 0.90 vs 0.60).")


def trends(res: dict) -> list[str]:
    """The paper's claims, checked on our numbers (MAE in m) with paired bootstrap
    intervals over the shared test frames (`compare`)."""
    m = {k: _mae(res, k) for k in res}
    out = []
    for a, b, what in (("cls", "l1", "with angle"), ("cls_noangle", "l1_noangle", "without angle"),
                       ("cls_nonoise", "l1_nonoise", "no noise")):
        out.append(f"Classification beats Regression-L1 on DF MAE ({what}): "
                   f"{_f(m.get(a), 3)} vs {_f(m.get(b), 3)} m: {compare(res, a, b, '<')}.")
    out.append(f"Angle conditioning helps classification: {_f(m.get('cls'), 3)} (angle) vs "
               f"{_f(m.get('cls_noangle'), 3)} m (no angle): "
               f"{compare(res, 'cls', 'cls_noangle', '<')}.")
    out.append(f"Training without noise is at least as good as with: "
               f"{_f(m.get('cls_nonoise'), 3)} (no noise) vs {_f(m.get('cls'), 3)} m (noise): "
               f"{compare(res, 'cls_nonoise', 'cls', '<=')}.")
    cr = [k for k in (r.name for r in RUNS) if k not in ("supervised", "depth_pred")
          and m.get(k) is not None]
    best = min(cr, key=lambda k: m[k]) if cr else None
    out.append(f"Supervised is the upper bound: {_f(m.get('supervised'), 3)} m vs the best "
               f"collision-replay model ({best or '-'}) {_f(m.get(best) if best else None, 3)} m: "
               f"{compare(res, 'supervised', best, '<=') if best else 'not measured'}.")
    ov = {k: _get(res.get(k), "overestimate") for k in ("ego_cls", "ego_l1")}
    out.append(f"Egocentric: classification beats Regression-L1 on MAE: "
               f"{_f(m.get('ego_cls'), 3)} vs {_f(m.get('ego_l1'), 3)} m: "
               f"{compare(res, 'ego_cls', 'ego_l1', '<')}; overestimates "
               f"{_f(ov['ego_cls'])} (classification) vs {_f(ov['ego_l1'])} (regression); the "
               f"paper: about 0.60 vs 0.90.")
    out.append(_ego_over(res))
    z = _reference(res, "zero", "mae")
    if z is not None and best:
        out.append(f"Against predicting DF = 0 everywhere (MAE {z:.3f} m), the best "
                   f"collision-replay model ({best}, {m[best]:.3f} m) is "
                   f"{100 * (1 - m[best] / z):.0f} % better.")
    return out


# ------------------------------------------------------------------ main
def select_runs(names: tuple[str, ...] | None) -> tuple[Run, ...]:
    """The runs to train, in training order (`RUNS[:6]`, the egocentric ones, the rest);
    names: a subset of their names (None: all). Unknown names are refused, listing the
    known ones, and so is a subset without the main run "cls"."""
    order = RUNS[:6] + EGO_RUNS + RUNS[6:]
    if names is None:
        return order
    known = [r.name for r in order]
    bad = [n for n in names if n not in known]
    if bad:
        raise ValueError(f"unknown run(s) {', '.join(bad)}; the suite's runs are "
                         f"{', '.join(known)}")
    if "cls" not in names:
        raise ValueError("runs must include 'cls', the main run the budget study, "
                         "topography and figures build on")
    return tuple(r for r in order if r.name in names)


def run_paper(out: str | Path, *, scale: str = "cpu", frames: int = 256,
              grid: int | None = None, homes: str = "gibson", progress: bool = True,
              figures: bool = True, report_only: bool = False,
              budgets: tuple[int, ...] | None = None,
              runs: tuple[str, ...] | None = None, other_test=None) -> Path:
    """Run (or resume) the whole suite into `out`; returns the report directory.
    grid: the evaluation grid (default the scale's: 64, tiny 16). homes: the procedural
    home preset of every dataset. budgets: the step budgets of the budget study
    (default `paper_budget.BUDGETS[scale]`; () skips it). runs: train and evaluate only
    these runs (names of RUNS and EGO_RUNS; default all; "cls" is always needed, the
    budget study, topography and figures build on it); the report names the rest as
    missing. report_only: rebuild the report from the results that exist (a partial
    run). other_test: another dataset (e.g. of imported scenes) whose test split every
    Table 1 run is also scored on (`paper_domain`: two more columns)."""
    from crjax.report import paper_budget
    from crjax.scene.procedural import home_style

    grid = check_scale(scale, grid)
    home_style(homes)
    chosen = select_runs(runs)
    other = None if other_test is None else Path(other_test)
    if other is not None:
        paper_domain.check(other)
    budgets = paper_budget.BUDGETS[scale] if budgets is None else tuple(budgets)
    out = Path(out)
    rep = out / "report"
    rep.mkdir(parents=True, exist_ok=True)
    timing_file = rep / "timing.json"
    timing = json.loads(timing_file.read_text()) if timing_file.is_file() else {}

    def timed(name, fn):
        t0 = time.perf_counter()
        v = fn()
        timing[name] = timing.get(name, 0.0) + time.perf_counter() - t0
        atomic_write_bytes(timing_file, _json_bytes(timing))
        return v

    save = lambda: atomic_write_bytes(timing_file, _json_bytes(timing))  # noqa: E731
    cls_cfg = load_config(RUNS[0], scale)
    if report_only:
        res, data, budget_res, lr_res, stats_res, breakdown = _existing(
            out, cls_cfg.steps, budgets, frames, progress)
        heads = paper_breakdown.existing_headings(out)
    else:
        data = timed("data", lambda: stage_data(out, scale, progress, homes))
        stats_res = timed("stats", lambda: stage_stats(out, data, frames, progress))
        res = stage_runs(out, scale, data, chosen, frames, grid, progress, timing, save)
        res["depthmap"] = timed("depthmap", lambda: stage_depthmap(out, scale, data, frames,
                                                                   grid, progress))
        nf = paper_domain.test_frames(data["noise"], frames)  # what evaluations are checked for
        budget_res = timed("budget study", lambda: paper_budget.stage_budget(
            out, cls_cfg, data["noise"], budgets, nf, grid, progress, _say))
        bases = {r.name: (load_config(r, scale), data[r.data]) for r in chosen
                 if r.name in paper_budget.LR_RUNS}
        lr_res = (timed("learning-rate experiment", lambda: paper_budget.stage_lr(
            out, bases, data["noise"], nf, grid, progress, _say)) if budgets else None)
        breakdown = timed("error breakdown", lambda: paper_breakdown.stage(
            out, res, data["noise"], nf, grid, _say, cls_cfg if budgets else None,
            progress))
        heads = timed("heading information", lambda: paper_breakdown.headings(
            out, res, data["noise"], _say, nf, grid))
    other_res = None
    if other is not None:
        other_res = (paper_domain.collect(out, RUNS, data, other) if report_only else
                     timed(f"on {other.name}", lambda: paper_domain.stage(
                         out, RUNS, res, data, other, frames, grid, cls_cfg.camera,
                         cls_cfg.replay_config(), progress, _say)))
    md1, md2 = _write_tables(rep, res, other_res, other)
    statements = trends(res)
    topo = None
    figs: list[str] = []
    if figures and (out / "data" / "noise" / "manifest.json").is_file():
        from crjax.report import paper_figures

        topo = timed("topography", lambda: paper_figures.topography_stage(out, data, frames, progress))
        figs = timed("figures", lambda: paper_figures.figures_stage(out, data, res, progress))
    missing = [r.name for r in RUNS + EGO_RUNS if r.name not in res]
    extra = {"homes": homes, "stats": stats_res, "budget": budget_res, "budgets": budgets,
             "breakdown": breakdown, "headings": heads,
             "main_steps": cls_cfg.steps,
             "lr": lr_res or {}, "lr_lines": paper_budget.lr_lines(out, res, lr_res),
             "other_lines": paper_domain.report_lines(other_res or {}, other) if other else []}
    if figures:
        extra["curves"] = curves_figure(out, rep / "learning_curves.png")
        if budget_res:
            extra["budget_png"] = paper_budget.figure(out, budget_res, cls_cfg.steps,
                                                      rep / "budget.png")
    _report(rep, scale, md1, md2, statements, res, topo, figs, timing, missing, grid, extra)
    total = sum(v for v in timing.values() if isinstance(v, (int, float)))
    _say(f"report: {rep / 'README.md'} (stages took {total / 3600:.2f} h in all)")
    return rep


def _write_tables(rep: Path, res: dict, other_res: dict | None = None,
                  other: Path | None = None) -> tuple[str, str]:
    """Table 1 and the egocentric table as Markdown and CSV in `rep`; their Markdown."""
    from crjax.evaluate.domain import tag

    md1, csv1, _ = table1(res, other_res, tag(other) if other is not None else None)
    md2, csv2, _ = ego_table(res)
    atomic_write_bytes(rep / "table1.md", (md1 + "\n").encode())
    atomic_write_bytes(rep / "table1.csv", csv1.encode())
    atomic_write_bytes(rep / "egocentric.md", (md2 + "\n").encode())
    atomic_write_bytes(rep / "egocentric.csv", csv2.encode())
    return md1, md2


def _existing(out: Path, main_steps: int, budgets, frames: int, progress: bool):
    """(results, data dirs, budget study, LR experiment, stats, breakdowns) that exist in
    `out`, for a report of a partial run (only the stats are computed, if missing)."""
    from crjax.report import paper_budget

    data = {k: out / "data" / k for k in ("noise", "nonoise", "ego")}
    have = all((d / "manifest.json").is_file() for d in data.values())
    return (collect(out), data, paper_budget.collect(out, main_steps, budgets),
            paper_budget.lr_result(out), stage_stats(out, data, frames, progress) if have
            else None, paper_breakdown.existing(out))


def curves_figure(out: Path, path: Path) -> str | None:
    """learning_curves.png: validation DF MAE per step of every run of the suite (one
    panel each), with the all-zero MAE on the same validation points."""
    from crjax.report.paper_budget import read_curve
    from crjax.report.plots import df_curve, new_figure, save_png

    curves = [(r, read_curve(out / "runs" / r.name)) for r in RUNS + EGO_RUNS]
    curves = [(r, c) for r, c in curves if c]
    if not curves:
        return None
    cols = 4
    rows = -(-len(curves) // cols)
    fig = new_figure(4.0 * cols, 3.0 * rows)
    axes = fig.subplots(rows, cols, squeeze=False, gridspec_kw={"hspace": 0.6, "wspace": 0.35})
    for ax, (r, c) in zip(axes.ravel(), curves):
        df_curve(ax, c, label=r.name)
        ax.set_title(f"{r.name}: {r.method}", fontsize=9)
    for ax in axes.ravel()[len(curves):]:
        ax.axis("off")
    return save_png(fig, path, 90)


def _report_homes(extra: dict) -> list[str]:
    from crjax.report import stats

    if not extra.get("stats"):
        return []
    return ["## The homes: statistics of the evaluation square", "",
            f"`crjax stats` of each dataset ({extra['homes']!r} homes), over the frames "
            "the methods are scored on, beside the paper's Gibson figures. Chance MAE is "
            "the MAE of predicting the training-set mean DF; the all-zero MAE is the "
            "mean DF.", "", stats.format_table(extra["stats"]),
            "![DF histogram](df_hist.png)", ""]


def _report_budget(extra: dict) -> list[str]:
    from crjax.report import paper_budget

    res = extra.get("budget") or {}
    if not res:
        return []
    rows = paper_budget.summary(res)
    any_r = next(iter(res.values()))
    zero = (any_r.get("zero") or {}).get("mae")
    chance = (any_r.get("chance") or {}).get("mae")
    flat = paper_budget.flattens_at(rows)
    lines = ["## Budget study (classification, angle, noise)", "",
             "Each budget is a run of its own with the paper's schedule stretched to it; "
             "test DF MAE on the suite's test frames.", "",
             paper_budget.table(rows, zero, chance), ""]
    pct = f"{100 * paper_budget.FLAT_GAIN:.0f} %"
    if flat is not None:
        lines.append(f"The curve flattens after {flat} steps: every doubling of the budget "
                     f"beyond it gains less than {pct} of MAE.")
    elif len(rows) < 2:
        lines.append(f"Only {len(rows)} budget evaluated so far: the curve needs at least "
                     "two (re-run the command to continue).")
    else:
        lines.append(f"The curve has not flattened within the budgets tried: the doubling "
                     f"to {rows[-1]['steps']} steps still gained "
                     f"{100 * rows[-1]['gain_over_previous']:.1f} % of MAE (flat: under "
                     f"{pct} at every further doubling).")
    main = extra["main_steps"]
    lines.append(f"The suite's runs train {main} steps (the main config's budget)" + (
        "; a longer budget still pays here, at a cost in time proportional to it for every "
        "run of the suite." if flat is None or flat > main else "."))
    lines += [""] + extra.get("lr_lines", []) + ["![budget study](budget.png)", ""]
    return lines


def _report(rep: Path, scale, md1, md2, statements, res, topo, figs, timing, missing,
            grid, extra: dict | None = None) -> None:
    extra = extra or {}
    chance = _reference(res, "chance", "mae")
    zero = _reference(res, "zero", "mae")
    all_free = _reference(res, "all_free", "iou")
    spec = _data_specs(scale, extra.get("homes", "gibson"))["noise"]
    sp, cfg = spec["splits"], spec["config"]
    lines = [f"# Collision Replay with crjax: reduced-scale reproduction ({scale} scale)", "",
             f"Procedural homes (the {extra.get('homes', 'gibson')!r} preset) instead of "
             f"Gibson scans ({sp['train']}/{sp['val']}/"
             f"{sp['test']} scenes, {cfg.walks_per_scene} walks x {cfg.steps} steps each); "
             "networks and training length per "
             f"experiments/configs/{'cpu' if scale == 'tiny' else scale}/"
             f"{' shrunk to a smoke test' if scale == 'tiny' else ''}. All methods are "
             "scored on the same test frames (the noisy dataset's test split; ground truth "
             f"from the scenes), on the {grid} x {grid} grid of the 4 m x 4 m square "
             "1.5-5.5 m in front of the camera, covered points only.", ""]
    lines += _report_homes(extra)
    if missing:
        lines += [f"**Partial run**: not yet trained/evaluated: {', '.join(missing)} "
                  "(re-run the command to continue; one run with `--runs` leaves the "
                  "others out).", ""]
    lines += ["## Table 1: remote prediction (distance function in m, floorplan IoU)", "", md1, "",
             f"Chance (training-set mean): MAE {_f(chance, 3)} m (paper: {PUBLISHED_CHANCE_MAE}). "
             f"Predicting DF = 0 everywhere: MAE {_f(zero, 3)} m (the ground-truth DF is 0 "
             "at most points of the square in these homes; the paper gives no such figure). "
             f"Calling every covered point free: floor IoU {_f(all_free, 3)}.", ""]
    lines += extra.get("other_lines") or []
    lines += ["## Egocentric prediction (32 x 32 RGB)", "", md2, "",
             "## The main method against the trivial baselines", ""]
    lines += [f"- {s}" for s in goals(res)]
    lines += paper_breakdown.why_goals(extra.get("breakdown") or {}, chance, zero)
    lines += paper_breakdown.against_depthmap(res, PUBLISHED, PUBLISHED_CHANCE_MAE)
    lines += ["", "## Trends (checked on our numbers)", ""]
    lines += [f"- {s}" for s in statements]
    lines += [f"- {s}" for s in paper_breakdown.why_trends(
        extra.get("breakdown") or {}, extra.get("headings") or {}, res, all_free,
        extra.get("lr") or {})]
    lines += [""] + paper_breakdown.report_lines(extra.get("breakdown") or {})
    if topo:
        lines += ["", "## Topography (AUROC of 'same location type', JS divergence "
                  "minimised over rotation)", "", "```", json.dumps(
                      {k: v for k, v in topo.items() if not isinstance(v, (list, dict))
                       or k in ("auroc", "type_counts")}, indent=1, default=float), "```",
                  "Points are drawn balanced over the location types (up to 3 per type and "
                  "frame); an AUROC involving a type with few points (see type_counts) is "
                  "a rough figure.",
                  "Paper: 0.72 over all five types, 0.87 open vs crowded, 0.55 wall vs corner."]
        a = (topo.get("auroc") or {}).get("all")
        if a is not None:
            lines += ["", f"AUROC over all location types {a:.3f}; goal >= {TOPO_GOAL}: "
                      f"{'holds' if a >= TOPO_GOAL else 'does NOT hold'}."]
    lines += [""] + _report_budget(extra)
    if extra.get("curves"):
        lines += ["## Learning curves", "", "Validation DF MAE (decoded on 64 fixed val "
                  "frames, 32 x 32 grid, decoding choices made on the same frames) at "
                  "every evaluation of every run.", "", "![learning curves](learning_curves.png)"]
    if figs:
        lines += ["", "## Figures", ""] + [f"![{Path(f).stem}]({Path(f).name})" for f in figs]
    total = sum(v for v in timing.values() if isinstance(v, (int, float)))
    lines += ["", "## Time (s)", "",
              f"Total {total:.0f} s = {total / 3600:.2f} h of wall time over every session of "
              "this output directory (a stage that was interrupted and resumed counts the "
              "attempt that finished it, not the time before the interruption; an evaluation "
              "redone under newer rules counts its last attempt).",
              "", "```", json.dumps(timing, indent=1), "```"]
    atomic_write_bytes(rep / "README.md", ("\n".join(lines) + "\n").encode())
