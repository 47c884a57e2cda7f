"""A smoke run of the whole reproduction suite (`crjax paper --scale tiny`), and resume."""
import csv
import json
import re

import pytest

from crjax.evaluate.run import current_result
from crjax.report import paper, paper_jobs

# the main run, a regression and an egocentric model: the other rows are these configs
# with other data, without the angle input or with another loss, or models trained and
# evaluated end to end in their own tests (supervised in test_baselines, depth in
# test_depth); every config is loaded in
# test_every_run_config_loads_and_runs_are_selected_by_name
TINY_RUNS = ("cls", "l1", "ego_cls")


def test_tiny_paper_suite_runs_end_to_end_and_resumes(tmp_path):
    out = tmp_path / "paper"
    # the budget study at the main config's own budget only: the cls run itself
    kw = dict(scale="tiny", frames=4, grid=16, progress=False, budgets=(3,), runs=TINY_RUNS)
    rep = paper.run_paper(out, **kw)
    md = (rep / "README.md").read_text()
    for section in ("## Table 1", "## Egocentric", "## Trends", "## Topography", "## Figures",
                    "## The homes", "## Budget study", "## Learning curves",
                    "## The main method against the trivial baselines",
                    "## Where the error comes from"):
        assert section in md, section
    rows = list(csv.DictReader(open(rep / "table1.csv")))
    assert [r["row"] for r in rows] == list(paper.TABLE1_ORDER)
    evaluated = {r["row"] for r in rows if r["mae"] != ""}
    assert evaluated == {"cls", "l1", "depthmap"}, evaluated
    assert float(rows[3]["paper_mae"]) == 0.11  # published numbers beside ours
    ego = list(csv.DictReader(open(rep / "egocentric.csv")))
    assert [r["row"] for r in ego] == ["ego_cls", "ego_l1"]
    assert ego[0]["mae"] != "" and ego[1]["mae"] == ""
    # the egocentric model's validation NLL at its true next actions is its own final one
    act = json.loads((out / "runs" / "ego_cls" / "eval" / "action_val.json").read_text())
    fin = json.loads((out / "runs" / "ego_cls" / "final.json").read_text())
    assert act["nll_true"] == pytest.approx(fin["val"]["nll"], rel=1e-5)
    assert act["samples"] > 0 and "Does the model use the next action?" in md
    for f in ("fig2_gridworld.png", "fig3_collision_maps.png", "fig4_distance_functions.png",
              "fig6_neighbours.png", "fig7_egocentric.png"):
        assert (rep / f).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", f
    # every goal is stated with its verdict; the trends name what was not run
    goals = md.split("## The main method against the trivial baselines")[1].split("##")[0]
    _check_goal_verdicts(goals, json.loads((out / "runs" / "cls" / "eval" /
                                            "test_metrics.json").read_text())["per_frame"])
    assert "Why (`crjax breakdown`" in goals and "with the occupancy known" in goals
    assert "Encoder or labels (`cls_occupied`" in goals
    assert "Predicted depthmap" in md and "gibson" in md
    partial = md.split("**Partial run**")[1].splitlines()[0]
    assert all(n in partial for n in ("cls_noangle", "l2", "supervised", "depth_pred", "ego_l1"))
    assert not any(f" {n}," in partial or f" {n} " in partial for n in TINY_RUNS)
    for f in ("budget.png", "learning_curves.png", "df_hist.png"):
        assert (rep / f).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", f
    # the error breakdown of cls and l1, on the suite's frames, in the report
    for name in ("cls", "l1", "cls_occupied"):
        b = json.loads((out / "runs" / name / "eval" / "breakdown_test.json").read_text())
        assert b["frames"] == 4 and b["grid"] == 16 and f"**{name}**" in md
        assert [r["name"] for r in b["rows"]][-1] == "the run, occupancy known"
    heads = json.loads((out / "runs" / "cls" / "eval" / "heading_val.json").read_text())
    assert heads["use_angle"] and heads["samples"] > 0 and heads["decode"]["frames"] == 4
    stats = json.loads((rep / "stats.json").read_text())
    assert {"noise train", "noise test", "nonoise test", "ego test"} <= set(stats)
    # a partial run's report names what is missing (report_only: nothing is run)
    import shutil

    stamps = {p: p.stat().st_mtime_ns for p in out.glob("runs/*/final.json")}
    # the chosen runs and the learning-rate experiment (no extra budget run)
    assert sorted(p.parent.name for p in stamps) == sorted(TINY_RUNS + ("cls_lr5",
                                                                        "cls_occupied"))
    rec = json.loads((out / "runs" / "cls_occupied" / "config.json").read_text())
    assert rec["config"]["occupied_points"] == 32
    # what a multi-process `crjax paper` trains before process 0 evaluates: these runs,
    # with these configs, on these datasets
    data = {k: out / "data" / k for k in ("noise", "nonoise", "ego")}
    jobs = paper_jobs.training_jobs(out, "tiny", TINY_RUNS, (3,), data, 4)
    assert sorted(j.workdir for j in jobs) == sorted(p.parent for p in stamps)
    for j in jobs:
        rec = json.loads((j.workdir / "config.json").read_text())
        assert rec["config"] == json.loads(json.dumps(j.config.to_dict())), j.name
        assert json.loads((j.workdir / "trained_on.json").read_text())["data_dir"] == \
            str(j.data.resolve()), j.name
    assert "Learning rate: the cls run with 5x" in md
    assert "Only 1 budget evaluated so far" in md  # no verdict on a curve of one point
    budget_part = md.split("Where each budget's error comes from")[1]
    assert "| 3 | " in budget_part
    # the decoding chosen on validation against the depthmap on the same frames and grid
    assert re.search(r"\| (paper|mean over headings): \d\.\d\d \[\d\.\d\d, \d\.\d\d\] \|",
                     budget_part)
    assert "At the largest budget (3 steps) the decoding chosen on validation" in budget_part
    assert (out / "report" / "depthmap_grid16.json").is_file()
    rules = json.loads((out / "runs" / "cls" / "eval" / "decode_rules_test.json").read_text())
    assert rules["step"] == 3 and rules["frames"] == 4 and set(rules["rules"]) == {
        "paper", "mean over headings"}
    shutil.rmtree(out / "runs" / "ego_cls" / "eval")
    rep = paper.run_paper(out, **kw, report_only=True, figures=False)
    md = (rep / "README.md").read_text()
    assert "ego_cls" in md.split("Partial run")[1].splitlines()[0]
    assert not (out / "runs" / "ego_cls" / "eval").exists()
    # resume: only the missing evaluation and one made under older calibration rules
    # (l1's, its version removed) are redone, nothing is retrained
    f = out / "runs" / "l1" / "eval" / "test_metrics.json"
    old = json.loads(f.read_text())
    del old["calibration"]["settings"]["version"]
    f.write_text(json.dumps(old))
    untouched = out / "runs" / "cls" / "eval" / "test_metrics.json"
    t_cls = untouched.stat().st_mtime_ns
    rep = paper.run_paper(out, **kw, figures=False)
    assert stamps == {p: p.stat().st_mtime_ns for p in out.glob("runs/*/final.json")}
    assert (out / "runs" / "ego_cls" / "eval" / "test_metrics.json").is_file()
    assert current_result(json.loads(f.read_text()))
    assert untouched.stat().st_mtime_ns == t_cls
    assert "ego_cls" not in (rep / "README.md").read_text().split("Partial run")[1].splitlines()[0]
    timing = json.loads((rep / "timing.json").read_text())
    assert timing["data"] > 0
    # the same as two processes (`crjax paper` on jax.distributed): both check the
    # datasets and find every run trained (checking each with the other), then they
    # leave the run and process 0 rebuilds the report alone, with everything kept
    # (training over processes is tested in test_cluster)
    t_report = (rep / "README.md").stat().st_mtime_ns
    out0, out1 = _paper_as_two_processes(out, "--frames", "4", "--grid", "16", "--budgets",
                                         "3", "--runs", ",".join(TINY_RUNS), "--no-figures")
    both, alone = out0.split("process 0: the suite is trained; evaluating it in one process: "
                             "crjax paper ")
    assert re.findall(r"\] data (\w+)", both) == ["noise", "nonoise", "ego"]
    assert alone.startswith(f"{out} --scale tiny --no-progress --frames 4") and \
        alone.splitlines()[0].endswith("--no-figures --num-processes 1 --process-id 0")
    assert re.findall(r"\] (?:evaluate|train) (\w+)", out0) == [] and "report: " in alone
    assert out1.splitlines()[-1] == ("process 1: the suite is trained; process 0 evaluates "
                                     "it and writes the report")
    assert "[paper" not in out1  # process 0 alone reports
    assert stamps == {p: p.stat().st_mtime_ns for p in out.glob("runs/*/final.json")}
    assert untouched.stat().st_mtime_ns == t_cls
    assert (rep / "README.md").stat().st_mtime_ns > t_report
    # a column for a test set of imported scenes, with each run's own choices; the
    # in-domain results stay as they were
    other = _imported_test_set(tmp_path)
    rep = paper.run_paper(out, **kw, figures=False, other_test=other)
    assert untouched.stat().st_mtime_ns == t_cls
    rows = {r["row"]: r for r in csv.DictReader(open(rep / "table1.csv"))}
    assert {n for n, r in rows.items() if r["other_mae"] != ""} == {"cls", "l1", "depthmap"}
    saved = json.loads((out / "runs" / "cls" / "eval" /
                        "test_metrics@own_homes_choices@noise.json").read_text())
    assert float(rows["cls"]["other_mae"]) == pytest.approx(saved["metrics"]["mae"])
    assert saved["calibration"]["settings"]["dataset_fingerprint"] == \
        json.loads((out / "data" / "noise" / "manifest.json").read_text())["fingerprint"]
    md = (rep / "README.md").read_text()
    assert "MAE on own_homes | IoU on own_homes |" in md and "1 of them imported" in md
    from crjax.datasets.dataset import DatasetError

    empty = tmp_path / "no_test"  # a manifest whose test split is empty: refused up front
    empty.mkdir()
    m = json.loads((other / "manifest.json").read_text())
    m["splits"]["test"]["num_scenes"] = 0
    (empty / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(DatasetError, match="has no test scenes"):
        paper.run_paper(out, **kw, figures=False, other_test=empty)
    # the main run at twice the budget, in OUT/x2 on OUT's datasets, its trends beside
    # the suite's and its DF MAE against the training frames
    rep2 = paper.run_paper(out, **dict(kw, runs=("cls",), budgets=None), figures=False,
                           budget_scale=2)
    assert rep2 == out / "x2" / "report" and (out / "x2" / "data").is_symlink()
    assert json.loads((out / "x2" / "runs" / "cls" / "final.json").read_text())["step"] == 6
    md = (rep2 / "README.md").read_text()
    assert "every run at 2 times its steps" in md and "## Budget study" not in md
    table = md.split("## The trends at 2x the budget")[1]
    assert "| claim | 3 steps | 6 steps |" in table
    assert "| Classification beats Regression-L1 (angle) | " in table
    assert (rep2 / "budget_frames.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert stamps == {p: p.stat().st_mtime_ns for p in out.glob("runs/*/final.json")}


def _paper_as_two_processes(out, *args: str) -> tuple[str, str]:
    """`crjax paper OUT --scale tiny ARGS` as two processes of one device each on a
    localhost coordinator; (stdout of process 0, of process 1), once both succeeded."""
    from crjax.cluster import free_port
    from multiproc import Procs, cluster_env, crjax

    argv, port = crjax("paper", str(out), "--scale", "tiny", "--no-progress", *args), free_port()
    with Procs() as procs:
        for i in range(2):
            procs.start(argv, devices=1, **cluster_env(port, i))
        (s0, out0, err0), (s1, out1, err1) = procs.wait(timeout=400)
    assert s0 == 0 and s1 == 0, (err0[-3000:], err1[-3000:])
    return out0, out1


GOAL_RATIO = re.compile(
    r"DF MAE of cls / MAE of (chance \(training-set mean\)|predicting 0) = (\d+\.\d+) \(95 % "
    r"interval \[(\d+\.\d+), (\d+\.\d+)\] over (\d+) frames\); goal <= (\d+\.\d+): "
    r"(holds|does NOT hold)\.")
GOAL_IOU = re.compile(
    r"Floor IoU of cls minus the all-free IoU \(per frame\) = ([+-]\d+\.\d+) \(95 % interval "
    r"\[(-?\d+\.\d+), (-?\d+\.\d+)\] over (\d+) frames\); goal >= \+(\d+\.\d+): "
    r"(holds|does NOT hold)\.")


def _verdict(value: float, op: str, goal: float):
    """'holds' / 'does NOT hold' for `value op goal` from a figure printed to 3
    decimals; None where the rounding leaves it open (the figure prints as the goal)."""
    if round(value, 3) == round(goal, 3):
        return None
    return "holds" if (value < goal if op == "<=" else value > goal) else "does NOT hold"


def _check_goal_verdicts(text: str, pf: dict):
    """The three goals of the main method (DF MAE <= 0.5 x chance and <= 0.8 x predicting 0,
    floor IoU >= the all-free IoU + 0.10, each decided by its whole 95 % interval) as the
    report states them: each verdict follows from the report's own interval, and each
    figure is the cls run's, recomputed here from its per-frame results."""
    ratios = GOAL_RATIO.findall(text)
    ious = GOAL_IOU.findall(text)
    assert len(ratios) == 2 and len(ious) == 1, text
    frames = len(pf["count"])
    want = {"chance (training-set mean)": (0.5, sum(pf["chance_abs_err"])),
            "predicting 0": (0.8, sum(pf["zero_abs_err"]))}
    for label, value, lo, hi, n, goal, said in ratios:
        goal_want, baseline = want.pop(label)
        assert float(goal) == goal_want and int(n) == frames
        assert float(lo) <= float(value) <= float(hi)
        assert float(value) == pytest.approx(sum(pf["abs_err"]) / baseline, abs=5e-4)
        v = _verdict(float(hi), "<=", goal_want)
        assert v in (None, said), (label, hi, said)
    [(value, lo, hi, n, goal, said)] = ious
    pairs = [(a, b) for a, b in zip(pf["iou"], pf["all_free_iou"], strict=True)
             if a is not None and b is not None]
    assert float(goal) == 0.10 and int(n) == len(pairs)
    assert float(value) == pytest.approx(sum(a - b for a, b in pairs) / len(pairs), abs=5e-4)
    assert float(lo) <= float(value) <= float(hi)
    v = _verdict(float(lo), ">=", 0.10)
    assert v in (None, said), (lo, said)


def _imported_test_set(tmp_path):
    """A dataset whose test split is one imported home (tests/home_meshes.py), in the
    shapes of the tiny suite's test split (1 scene of 96 x 96 cells, 2 walks of 120
    steps; 0.1 m cells to fit), so the suite's compiled evaluations serve."""
    from crjax.config import WalkConfig
    from crjax.datasets import dataset
    from home_meshes import corpus

    corpus()["thin_slab"].mesh.export(tmp_path / "flat.glb")
    lst = tmp_path / "homes.json"
    lst.write_text(json.dumps([{"file": "flat.glb", "split": "test"}]))
    out = tmp_path / "own_homes"
    dataset.generate(out, scenes=lst, progress=False, grid=(96, 96), cell=0.1,
                     config=WalkConfig(steps=120, walks_per_scene=2))
    return out


def test_every_run_config_loads_and_runs_are_selected_by_name(capsys):
    from crjax.cli import build_parser

    for scale in ("cpu", "paper", "tiny"):
        for r in paper.RUNS + paper.EGO_RUNS:
            cfg = paper.load_config(r, scale)
            assert cfg.steps >= 1 and cfg.model_config().kind in (
                "remote", "egocentric", "supervised", "depth"), (scale, r.name)
            if scale == "tiny":
                assert cfg.steps == 3 and cfg.model_config().base_width == 4
    names = [r.name for r in paper.select_runs(None)]
    assert sorted(names) == sorted(r.name for r in paper.RUNS + paper.EGO_RUNS)
    assert [r.name for r in paper.select_runs(("l1", "cls"))] == ["cls", "l1"]
    with pytest.raises(ValueError, match="unknown run.*castle.*the suite's runs are cls, l1"):
        paper.select_runs(("cls", "castle"))
    with pytest.raises(ValueError, match="must include 'cls'"):
        paper.select_runs(("l1",))
    # the CLI's help names every run, in training order
    with pytest.raises(SystemExit):
        build_parser().parse_args(["paper", "--help"])
    assert ", ".join(names) in " ".join(capsys.readouterr().out.split())


def test_budget_summary_gain_and_flattening():
    from crjax.report import paper_budget as PB

    def res(mae):
        return {"metrics": {"mae": mae, "iou": 0.5}, "zero": {"mae": 0.25},
                "chance": {"mae": 0.32}}

    rows = PB.summary({3000: res(0.20), 1500: res(0.21), 6000: res(0.195), 12000: res(0.194)})
    assert [r["steps"] for r in rows] == [1500, 3000, 6000, 12000]
    assert rows[0]["gain_over_previous"] is None
    assert rows[1]["gain_over_previous"] == pytest.approx(0.01 / 0.21)
    # 3000 -> 6000 gains 2.5 % < 3 %: the curve flattens after 3000 steps
    assert PB.flattens_at(rows) == 3000
    assert PB.flattens_at(PB.summary({1: res(0.4), 2: res(0.3), 4: res(0.2)})) is None
    # a small gain followed by larger ones (the gibson CPU suite: +0.3 %, +3.6 %, +5.2 %)
    # is not flat
    late = PB.summary({1500: res(0.207), 3000: res(0.2064), 6000: res(0.199),
                       12000: res(0.1886)})
    assert PB.flattens_at(late) is None
    assert PB.flattens_at(PB.summary({1: res(0.3), 2: res(0.2), 4: res(0.199),
                                      8: res(0.1985)})) == 2
    t = PB.table(rows, 0.25, 0.32)
    assert "| 3000 | 0.200 | +4.8 % | 0.500 | 0.80 | 0.62 |" in t


def test_scale_grid_mismatch_refused_before_training(tmp_path):
    with pytest.raises(ValueError, match="predicts a 16 x 16 floorplan; evaluate the suite "
                                         "with grid=16"):
        paper.run_paper(tmp_path / "p", scale="tiny", grid=64, progress=False)
    assert not (tmp_path / "p" / "data").exists()
    assert paper.check_scale("tiny", None) == 16 and paper.check_scale("cpu", None) == 64
    with pytest.raises(ValueError, match="unknown home preset"):
        paper.run_paper(tmp_path / "q", scale="tiny", homes="castle", progress=False)


def test_compare_states_the_verdict_and_its_interval():
    def res(errs, counts):
        return {"metrics": {"mae": sum(errs) / sum(counts)}, "frames": len(errs), "seed": 0,
                "per_frame": {"abs_err": errs, "count": counts}}

    n = [10] * 40
    good = res([1.0 + 0.01 * i for i in range(40)], n)
    bad = res([2.0 + 0.01 * i for i in range(40)], n)
    noisy = res([1.0 + 0.01 * i + (0.5 if i % 2 else -0.5) for i in range(40)], n)
    r = {"good": good, "bad": bad, "noisy": noisy, "old": {"metrics": {"mae": 0.5}}}
    s = paper.compare(r, "good", "bad", "<")
    assert s.startswith("holds") and "significant" in s and "-0.100" in s
    assert paper.compare(r, "bad", "good", "<").startswith("does NOT hold")
    assert "within the noise" in paper.compare(r, "good", "noisy", "<")
    assert "no per-frame errors" in paper.compare(r, "good", "old", "<")
    assert paper.compare(r, "good", "missing") == "not measured"


def test_current_result_checks_rules_frames_and_grid():
    from crjax.evaluate.calibrate import CALIBRATION_VERSION

    good = {"calibration": {"settings": {"version": CALIBRATION_VERSION}},
            "per_frame": {"zero_abs_err": [0.1]}, "frames": 256, "grid": 64}
    assert current_result(good) and current_result(good, 256, 64)
    # e.g. `crjax breakdown` calibrating an unevaluated run on its own grid
    assert not current_result({**good, "grid": 32}, 256, 64)
    assert not current_result({**good, "frames": 48}, 256, 64)
    ego = {k: v for k, v in good.items() if k != "grid"}  # egocentric: no grid
    assert current_result(ego, 256, 64)
    assert not current_result({**good, "calibration": {"settings": {"version": 1}}})
    assert not current_result({**good, "per_frame": {}})


def test_occupancy_experiment_verdict_follows_the_goal():
    from crjax.report import paper_breakdown as pb

    def bd(mae, occl, auroc):
        parts = {"occupied": 0.01, "visible free": 0.07, "occluded free": occl}
        return {"frames": 8, "grid": 16,
                "free_auroc": {"the run": auroc, "visible in the frame": 0.7},
                "rows": [{"mae": 0.25, "parts": {"occupied": 0.0, "visible free": 0.14,
                                                 "occluded free": 0.10}},
                         {"mae": mae, "parts": parts}, {"mae": 0.13, "parts": parts}]}

    main = bd(0.21, 0.10, 0.66)
    short = pb.why_goals({"cls": main, "cls_occupied": bd(0.18, 0.095, 0.76)}, 0.32, 0.25)
    assert "explain only part of the gap" in short[1] and "within 10 %" in short[1]
    assert "goal 0.160" in short[1] and "0.180 m against 0.210 m" in short[1]
    partial = pb.why_goals({"cls": main, "cls_occupied": bd(0.18, 0.05, 0.76)}, 0.32, 0.25)
    assert "only part" in partial[1] and "within 10 %" not in partial[1]
    enough = pb.why_goals({"cls": main, "cls_occupied": bd(0.15, 0.05, 0.80)}, 0.32, 0.25)
    assert "what limits the method" in enough[1]
    assert len(pb.why_goals({"cls": main}, 0.32, 0.25)) == 1  # no experiment, no line


def test_against_depthmap_pairs_the_run_with_the_visible_floor_as_the_paper_did():
    from crjax.report import paper_breakdown as pb

    n = 40
    dm_err = [1.0 + 0.05 * i for i in range(n)]
    dm_iou = [0.3 + 0.01 * i for i in range(n)]
    dm_iou[3] = None  # nothing seen free and nothing free: undefined for the depthmap
    depthmap = {"frames": n, "seed": 0, "per_frame": {
        "abs_err": dm_err, "count": [10] * n, "iou": dm_iou,
        "chance_abs_err": [2 * e for e in dm_err]}}
    cls = {"frames": n, "seed": 0, "per_frame": {
        "abs_err": [1.5 * e for e in dm_err], "count": [10] * n,
        "iou": [0.05 + (v or 0.0) for v in dm_iou]}}
    published = {"cls": {"mae": 0.12, "iou": 0.50}, "depthmap": {"mae": 0.10, "iou": 0.60}}
    [line] = pb.against_depthmap({"cls": cls, "depthmap": depthmap}, published, 0.40)
    # every frame in the same proportions, so the intervals collapse onto the ratios
    assert "cls / depthmap = 1.50 (95 % interval [1.50, 1.50]) against the paper's " \
        "0.12 / 0.10 = 1.20" in line
    assert "39 frames where both are defined) = +0.050 (95 % interval [+0.050, " \
        "+0.050]) against the paper's -0.10" in line
    assert "0.50 (95 % interval [0.50, 0.50]) x chance here, against 0.25 x" in line
    assert "would be at 0.60 x chance" in line and "asks for 1.00 x the depthmap" in line
    other = {**depthmap, "seed": 1}
    assert pb.against_depthmap({"cls": cls, "depthmap": other}, published, 0.40) == []
    assert pb.against_depthmap({"cls": cls}, published, 0.40) == []


def test_why_trends_explain_only_the_failing_ones():
    from crjax.report import paper_breakdown as pb

    def bd(mae, vis):
        return {"rows": [{}, {"mae": mae, "parts": {"visible free": vis}}]}

    heads = {"cls": {"nll_true": 1.88, "nll_random": 2.09},
             "cls_noangle": {"nll_true": 1.98, "nll_random": 1.98}}
    res = {"cls": {"metrics": {"mae": 0.206}}, "cls_noangle": {"metrics": {"mae": 0.199}},
           "supervised": {"metrics": {"mae": 0.253, "iou": 0.475, "recall": 0.94,
                                      "precision": 0.5}}}
    found = {"cls": bd(0.206, 0.092), "cls_noangle": bd(0.199, 0.083)}
    angle, sup = pb.why_trends(found, heads, res, 0.463)
    assert "1.880 with the true headings and 2.090 with random ones" in angle
    assert "1.980 for the no-angle model" in angle
    assert "0.092 with angle, 0.083 without" in angle and "0.114 and 0.116" in angle
    assert "IoU 0.475 against 0.463" in sup and "recall 0.94" in sup
    assert "DF MAE is 0.253 m against 0.199 for the best" in sup
    assert "averaged first" not in angle and "learning rates" not in sup
    # at the learning rate chosen on validation among three
    res["supervised"]["lr_choice"] = {"chosen": "supervised_lr5", "runs": dict.fromkeys(
        ("supervised_lr5", "supervised", "supervised_lr25"))}
    sup = pb.why_trends(found, heads, res, 0.463)[1]
    assert "its floorplan at the best of 3 learning rates on validation has IoU 0.475" in sup
    heads["cls"]["decode"] = {"frames": 8, "grid": 16, "rules": {
        "paper": {"mae": 0.206}, "mean over headings": {"mae": 0.198}}}
    angle = pb.why_trends(found, heads, res, 0.463)[0]
    assert "0.198 m instead of 0.206 m by the paper's rule" in angle
    assert "against 0.199 m for the no-angle model" in angle
    # where the trends hold, nothing to explain
    res["cls"]["metrics"]["mae"] = 0.150
    res["supervised"]["metrics"]["mae"] = 0.100
    assert pb.why_trends(found, heads, res, 0.463) == []
    assert pb.why_trends({}, {}, {}, None) == []


def test_learning_rate_lines_pair_each_run_with_its_experiment(tmp_path):
    from crjax.report import paper_budget as pbud

    def result(errs, iou):
        return {"metrics": {"mae": sum(errs) / len(errs), "iou": iou},
                "per_frame": {"abs_err": errs, "count": [1.0] * len(errs)}}

    vals = {"cls": {"nll": 1.9}, "cls_lr5": {"nll": 1.8}}
    for name, val in vals.items():
        (tmp_path / "runs" / name).mkdir(parents=True)
        (tmp_path / "runs" / name / "final.json").write_text(json.dumps({"val": val}))
    res = {"cls": result([0.3, 0.2, 0.1, 0.2], 0.47)}
    assert pbud.lr_lines(tmp_path, res, {}) == []  # no experiment yet
    fast = {"cls": result([0.2, 0.1, 0.1, 0.2], 0.48)}
    lines = [x for x in pbud.lr_lines(tmp_path, res, fast) if x]
    assert len(lines) == 1 and "(cls_lr5)" in lines[0]
    assert "val NLL 1.800 against 1.900" in lines[0]
    assert "test DF MAE 0.150 against 0.200 m (difference -0.050" in lines[0]
    assert "floor IoU 0.480 against 0.470" in lines[0]
    assert pbud.lr_lines(tmp_path, res, None) == []


def test_supervised_learning_rate_is_chosen_on_validation_not_test(tmp_path):
    from crjax.report import paper_budget as pbud

    def run(name, val_maes, test_mae):
        (tmp_path / "runs" / name).mkdir(parents=True)
        recs = [{"kind": "train", "step": 1, "loss": 1.0}] + [
            {"kind": "val", "step": 10 * (i + 1), "df_mae": v} for i, v in enumerate(val_maes)]
        (tmp_path / "runs" / name / "metrics.jsonl").write_text(
            "\n".join(json.dumps(r) for r in recs) + "\n")
        return {"metrics": {"mae": test_mae}, "step": 20}

    assert pbud.LR_CHOICE["supervised"] == (1.0, 5.0, 25.0)
    assert [pbud.choice_name("supervised", f) for f in (1.0, 5.0, 25.0)] == [
        "supervised", "supervised_lr5", "supervised_lr25"]
    # the last probe decides (not the best one, not the test split)
    cands = {"supervised": run("supervised", [0.30, 0.25], 0.20),
             "supervised_lr5": run("supervised_lr5", [0.20, 0.24], 0.24),
             "supervised_lr25": run("supervised_lr25", [0.40, 0.26], 0.22)}
    got = pbud.choose_lr(tmp_path, "supervised", cands)
    assert got["metrics"]["mae"] == 0.24 and got["lr_choice"]["chosen"] == "supervised_lr5"
    runs = got["lr_choice"]["runs"]
    assert list(runs) == ["supervised_lr5", "supervised", "supervised_lr25"]
    assert runs["supervised_lr25"] == {"factor": 25.0, "val_df_mae": 0.26, "test_mae": 0.22}
    line = pbud.choice_lines({"supervised": got})[0]
    assert "among 3 runs" in line and "supervised_lr5 (5x): val 0.240, test 0.240" in line
    assert line.endswith("Its Table 1 row is supervised_lr5.")
    # a partial run: chosen among the candidates evaluated so far
    (tmp_path / "runs" / "supervised_lr25" / "eval").mkdir()
    (tmp_path / "runs" / "supervised_lr25" / "eval" / "test_metrics.json").write_text(
        json.dumps(cands["supervised_lr25"]))
    part = pbud.existing_choice(tmp_path, {"supervised": cands["supervised"]})["supervised"]
    assert part["lr_choice"]["chosen"] == "supervised" and len(part["lr_choice"]["runs"]) == 2
    cfg = paper.load_config(paper.RUNS[5], "cpu")
    (wd, lr25), = [v for k, v in pbud.choice_runs(tmp_path, "supervised", cfg).items()
                   if k == "supervised_lr25"]
    assert wd == tmp_path / "runs" / "supervised_lr25"
    assert lr25.lr_peak == pytest.approx(25 * cfg.lr_peak) and lr25.steps == cfg.steps


def test_a_budget_scaled_suite_scales_steps_and_links_the_data(tmp_path):
    from crjax.report import paper_plan, paper_scaled

    assert paper_plan.scaled("cpu", 8) == "cpu-x8" and paper_plan.scaled("cpu", 1) == "cpu"
    s = paper_plan.get_scale("cpu-x8")
    assert (s.base, s.configs, s.grid, s.steps_factor) == ("cpu", "cpu", 64, 8)
    for bad in ("cpu-x1", "cpu-x", "gpu-x8", "cpu-x2.5"):
        with pytest.raises(ValueError, match="scale must be one of"):
            paper_plan.get_scale(bad)
    base, big = (paper.load_config(paper.RUNS[0], n) for n in ("cpu", "cpu-x8"))
    assert big.steps == 8 * base.steps == 24000 and big.warmup_steps == 8 * base.warmup_steps
    assert big.to_dict() | {"steps": base.steps} == base.to_dict()  # nothing else changes
    assert paper.load_config(paper.RUNS[0], "tiny-x2").steps == 6
    # OUT/x8 on OUT's datasets; its main run is the budget study's run of that config
    out = tmp_path / "suite"
    budget = out / "runs" / "budget_24000"
    budget.mkdir(parents=True)
    (budget / "config.json").write_text(json.dumps({"config": big.to_dict()}))
    sub, name = paper_scaled.prepare(out, "cpu", 8)
    assert (sub, name) == (out / "x8", "cpu-x8")
    assert (sub / "data").resolve() == (out / "data").resolve()
    assert (sub / "runs" / "cls").resolve() == budget.resolve()
    assert paper_scaled.prepare(out, "cpu", 8) == (sub, name)  # again: as it was
    assert paper_scaled.prepare(out, "cpu", 1) == (out, "cpu")
    # another config at that budget is not reused
    other = tmp_path / "other"
    (other / "runs" / "budget_24000").mkdir(parents=True)
    (other / "runs" / "budget_24000" / "config.json").write_text(
        json.dumps({"config": dict(big.to_dict(), seed=1)}))
    sub, _ = paper_scaled.prepare(other, "cpu", 8)
    assert not (sub / "runs" / "cls").exists()
    for bad in (0, -2, 2.0, True):
        with pytest.raises(ValueError, match="budget scale must be a positive integer"):
            paper_scaled.prepare(tmp_path / "bad", "cpu", bad)
    assert not (tmp_path / "bad").exists()
    own = tmp_path / "own"
    (own / "x2" / "data").mkdir(parents=True)
    with pytest.raises(ValueError, match="holds datasets of its own"):
        paper_scaled.prepare(own, "cpu", 2)


def test_trend_table_states_each_claim_at_both_budgets():
    from crjax.report import paper_scaled

    def result(errs):
        return {"metrics": {"mae": sum(errs) / len(errs)}, "frames": len(errs), "seed": 0,
                "per_frame": {"abs_err": errs, "count": [1.0] * len(errs)}}

    small = {"cls": result([0.3, 0.2, 0.2, 0.3]), "cls_noangle": result([0.2, 0.2, 0.2, 0.2]),
             "supervised": result([0.3, 0.3, 0.3, 0.3])}
    big = {"cls": result([0.1, 0.1, 0.1, 0.1]), "cls_noangle": result([0.2, 0.2, 0.2, 0.3]),
           "supervised": {"metrics": {"mae": 0.05}}}
    rows = {r.split(" | ")[0][2:]: r for r in
            paper_scaled.trend_table(small, big, 3000, 24000).splitlines()[2:]}
    assert len(rows) == len(paper_scaled.CLAIMS)
    angle = rows["Angle conditioning helps classification"]
    assert "| 0.250 vs 0.200: does NOT hold (+0.050 [" in angle
    assert "| 0.100 vs 0.225: holds (-0.125 [-0.175, -0.100], significant) |" in angle
    sup = rows["Supervised is the upper bound"]  # against the best replay run of each
    assert "0.300 vs 0.200: does NOT hold" in sup and sup.endswith("| 0.050 vs 0.100: holds |")
    assert rows["Classification beats free space"].endswith("not measured | not measured |")


def test_budget_table_gives_both_rules_the_parts_and_auroc():
    from crjax.report import paper_breakdown as pb

    def detail(paper_mae, mean_mae, occ, vis, hidden, auroc):
        parts = {"occupied": occ, "visible free": vis, "occluded free": hidden}
        return {"rules": {"rules": {"paper": {"mae": paper_mae},
                                    "mean over headings": {"mae": mean_mae}}},
                "breakdown": {"rows": [{"parts": {"occluded free": 0.4}}, {"parts": parts}],
                              "free_auroc": {"the run": auroc, "visible in the frame": 0.698}}}

    t = pb.budget_table({24000: detail(0.18, 0.17, 0.1, 0.03, 0.05, 0.71),
                         3000: detail(0.21, 0.20, 0.1, 0.05, 0.06, 0.66)},
                        {3000: {"metrics": {"iou": 0.473}}})
    lines = t.splitlines()
    assert lines[2] == ("| 3000 | 0.210 | 0.200 | - | 0.100 | 0.050 | 0.060 (0.400) | "
                        "0.660 (0.698) | 0.473 |")  # no per-frame errors: no ratio
    assert lines[3].startswith("| 24000 | 0.180 | 0.170 |") and lines[3].endswith("| - |")
