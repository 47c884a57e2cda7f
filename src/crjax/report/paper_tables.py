"""The tables and claims of the reproduction suite's report (`crjax.report.paper`):
Table 1 and the egocentric table (Markdown and CSV, the published numbers beside ours),
the main method's goals against the trivial baselines and the paper's trend statements,
each checked with a paired bootstrap interval over the shared test frames."""
from __future__ import annotations

import csv
import io
import math
from pathlib import Path

from crjax.atomic import atomic_write_bytes
from crjax.report import paper_domain
from crjax.report.paper_plan import EGO_RUNS, PUBLISHED, RUNS, TABLE1_ORDER


def _get(r: dict | None, k: str):
    if r is None:
        return None
    m = r.get("metrics", r)
    v = m.get(k)
    return None if v is None or (isinstance(v, float) and not math.isfinite(v)) else float(v)


def fmt(v, d=2) -> str:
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
        cells = [x["method"], x["angle"], x["noise"], fmt(x["mae"]), fmt(x["rmse"]),
                 fmt(x["within"]), fmt(x["iou"]), fmt(x["overestimate"]),
                 fmt(x["occluded_free_mae"]), fmt(x["paper_mae"]), fmt(x["paper_rmse"]),
                 fmt(x["paper_within"]), fmt(x["paper_iou"])]
        if other is not None:
            cells += [fmt(x["other_mae"]), fmt(x["other_iou"])]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines), as_csv(rows), rows


def ego_table(results: dict) -> tuple[str, str, list[dict]]:
    rows = []
    for r in EGO_RUNS:
        if r.name not in PUBLISHED:  # the models that hear: `paper_echo`
            continue
        x = results.get(r.name)
        pub = PUBLISHED[r.name]
        rows.append({"row": r.name, "method": r.method,
                     **{k: _get(x, k) for k in ("mae", "rmse", "within", "overestimate")},
                     **{f"paper_{k}": pub.get(k) for k in ("mae", "rmse", "within",
                                                           "overestimate")}})
    lines = ["| method | MAE | RMSE | % <= 0.25 m | overestimates | paper MAE | paper RMSE | "
             "paper % <= t | paper overestimates |", "|" + "---|" * 9]
    for x in rows:
        lines.append("| " + " | ".join([x["method"], fmt(x["mae"]), fmt(x["rmse"]),
                                        fmt(x["within"]), fmt(x["overestimate"]),
                                        fmt(x["paper_mae"]), fmt(x["paper_rmse"]),
                                        fmt(x["paper_within"]), fmt(x["paper_overestimate"])])
                     + " |")
    return "\n".join(lines), as_csv(rows), rows


def as_csv(rows: list[dict]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0].keys()))
    w.writeheader()
    for r in rows:
        w.writerow({k: ("" if v is None else v) for k, v in r.items()})
    return buf.getvalue()


def reference(res: dict, key: str, field: str):
    """`field` of the reference `key` ('chance', 'zero', 'all_free') of the first result
    in `res` that has one (the Table 1 runs come first and share their test frames), or
    None."""
    return next((r[key].get(field) for r in res.values() if isinstance(r, dict) and r.get(key)),
                None)


def _mae(res: dict, name: str):
    return _get(res.get(name), "mae")


def paired(res: dict, a: str, b: str, op: str = "<") -> dict | None:
    """"MAE of `a` {op} MAE of `b`" ('<': a is better; '<=': a is at least as good) on
    our numbers: {"a", "b" (the MAEs), "holds"} and, when both results carry per-frame
    sums of the same frames, the paired bootstrap interval of a - b
    (`metrics.paired_bootstrap_mae`: diff, lo, hi, frames) and "significant" (the 95 %
    interval excludes 0); None where either is not measured."""
    from crjax.evaluate.metrics import paired_bootstrap_mae

    ma, mb = _mae(res, a), _mae(res, b)
    if ma is None or mb is None:
        return None
    v = {"a": ma, "b": mb, "holds": bool(ma < mb if op == "<" else ma <= mb)}
    pa, pb = (res[a].get("per_frame"), res[b].get("per_frame"))
    if (pa and pb and len(pa["count"]) == len(pb["count"])
            and res[a].get("frames") == res[b].get("frames")
            and res[a].get("seed") == res[b].get("seed")):
        ci = paired_bootstrap_mae(pa["abs_err"], pa["count"], pb["abs_err"], pb["count"])
        v.update(ci, significant=bool(ci["hi"] < 0 or ci["lo"] > 0))
    return v


def compare(res: dict, a: str, b: str, op: str = "<") -> str:
    """The verdict of `paired` in words: 'holds' / 'does NOT hold', and the interval of
    the difference with whether it excludes 0."""
    v = paired(res, a, b, op)
    if v is None:
        return "not measured"
    verdict = "holds" if v["holds"] else "does NOT hold"
    if "diff" not in v:
        return verdict + " (no per-frame errors for an interval)"
    return (f"{verdict} (difference {v['diff']:+.3f} m, 95 % interval [{v['lo']:+.3f}, "
            f"{v['hi']:+.3f}] over {v['frames']} frames: "
            f"{'significant' if v['significant'] else 'within the noise'})")


def best_replay(res: dict) -> str | None:
    """The collision-replay run of RUNS with the lowest DF MAE in `res` (None: none)."""
    cr = [r.name for r in RUNS if r.name not in ("supervised", "depth_pred")
          and _mae(res, r.name) is not None]
    return min(cr, key=lambda k: _mae(res, k)) if cr else None


GOALS = {"chance": 0.5, "zero": 0.8, "iou_gain": 0.10}
TOPO_GOAL = 0.65
"""What the main method must reach (the reproduction's goals): DF MAE at most 0.5 x
chance and 0.8 x all-zero, floor IoU at least the all-free IoU + 0.10."""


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
                   f"{fmt(m.get(a), 3)} vs {fmt(m.get(b), 3)} m: {compare(res, a, b, '<')}.")
    out.append(f"Angle conditioning helps classification: {fmt(m.get('cls'), 3)} (angle) vs "
               f"{fmt(m.get('cls_noangle'), 3)} m (no angle): "
               f"{compare(res, 'cls', 'cls_noangle', '<')}.")
    out.append(f"Training without noise is at least as good as with: "
               f"{fmt(m.get('cls_nonoise'), 3)} (no noise) vs {fmt(m.get('cls'), 3)} m (noise): "
               f"{compare(res, 'cls_nonoise', 'cls', '<=')}.")
    best = best_replay(res)
    out.append(f"Supervised is the upper bound: {fmt(m.get('supervised'), 3)} m vs the best "
               f"collision-replay model ({best or '-'}) {fmt(m.get(best) if best else None, 3)} m: "
               f"{compare(res, 'supervised', best, '<=') if best else 'not measured'}.")
    ov = {k: _get(res.get(k), "overestimate") for k in ("ego_cls", "ego_l1")}
    out.append(f"Egocentric: classification beats Regression-L1 on MAE: "
               f"{fmt(m.get('ego_cls'), 3)} vs {fmt(m.get('ego_l1'), 3)} m: "
               f"{compare(res, 'ego_cls', 'ego_l1', '<')}; overestimates "
               f"{fmt(ov['ego_cls'])} (classification) vs {fmt(ov['ego_l1'])} (regression); the "
               f"paper: about 0.60 vs 0.90.")
    out.append(_ego_over(res))
    z = reference(res, "zero", "mae")
    if z is not None and best:
        out.append(f"Against predicting DF = 0 everywhere (MAE {z:.3f} m), the best "
                   f"collision-replay model ({best}, {m[best]:.3f} m) is "
                   f"{100 * (1 - m[best] / z):.0f} % better.")
    return out


def write_tables(rep: Path, res: dict, other_res: dict | None = None,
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
