"""The echolocation table of `crjax paper`, on results made up here: every row in its
place beside the paper's figures, predicting 0 and chance from the egocentric results,
and each comparison's verdict with its paired interval (the worse model loses)."""
import numpy as np

from crjax.report import paper_echo


def _result(errors, zero=0.9, chance=0.7):
    e = np.asarray(errors, float)
    return {"metrics": {"mae": float(e.mean()), "rmse": float(np.sqrt((e ** 2).mean())),
                        "within": float((e <= 0.25).mean()), "overestimate": 0.5},
            "per_frame": {"abs_err": e.tolist(), "count": [1] * len(e)},
            "frames": len(e), "seed": 0, "zero": {"mae": zero}, "chance": {"mae": chance}}


def test_the_table_and_its_comparisons(tmp_path):
    rng = np.random.default_rng(0)
    base = rng.uniform(0.2, 1.0, 200)
    res = {"ego_cls": _result(base), "ego_echo_cls": _result(base * 0.8),
           "ego_fused_cls": _result(base * 0.8 + 0.0001 * rng.standard_normal(200)),
           "ego_l1": _result(base * 1.5)}
    md, rows = paper_echo.echo_table(res)
    by = {r["row"]: r for r in rows}
    assert [r["row"] for r in rows] == ["ego_cls", "ego_echo_cls", "ego_fused_cls", "ego_l1",
                                        "ego_echo_l1", "ego_fused_l1", "zero", "chance"]
    assert by["ego_echo_cls"]["mae"] == np.float64(base.mean() * 0.8)
    assert by["ego_echo_cls"]["paper_mae"] == 0.58 and by["ego_cls"]["paper_mae"] == 0.64
    assert by["ego_echo_l1"]["mae"] is None and by["ego_l1"]["paper_mae"] is None
    assert by["zero"]["mae"] == 0.9 and by["chance"]["mae"] == 0.7
    assert md.count("\n") == len(rows) + 1 and "| Classification, echo |" in md
    lines = paper_echo.echo_lines(res)
    echo_vs_vision, fused_vs_echo = lines[0], lines[1]
    assert echo_vs_vision.startswith("Echo beats vision (Classification): holds")
    assert "significant" in echo_vs_vision and "within the noise" not in echo_vs_vision
    assert "within the noise" in fused_vs_echo  # a tie is no win
    assert lines[3].endswith("not measured.")  # no echo regression run
    text = paper_echo.write_echo(tmp_path, res)
    assert text.startswith("## Echolocation") and (tmp_path / "echolocation.csv").is_file()
    assert (tmp_path / "echolocation.md").read_text().startswith("| method |")


def test_the_validation_nll_of_each_classification_run_beside_its_mae(tmp_path):
    """The runs' final.json validation NLL in the table (the prior in the chance row),
    and in words with the lowest NLL beside the lowest MAE, which may differ."""
    import json

    rng = np.random.default_rng(1)
    base = rng.uniform(0.2, 1.0, 100)
    res = {}
    for name, scale, nll in (("ego_cls", 1.0, 1.817), ("ego_echo_cls", 0.8, 1.991),
                             ("ego_fused_cls", 0.9, 1.784)):
        run = tmp_path / name
        run.mkdir()
        (run / "final.json").write_text(json.dumps(
            {"val": {"loss": nll, "nll": nll, "prior_nll": 2.122}}))
        res[name] = {**_result(base * scale), "run": str(run)}
    res["ego_l1"] = {**_result(base * 1.5), "run": str(tmp_path / "missing")}
    md, rows = paper_echo.echo_table(res)
    by = {r["row"]: r for r in rows}
    assert by["ego_cls"]["val_nll"] == 1.817 and by["ego_fused_cls"]["val_nll"] == 1.784
    assert by["ego_l1"]["val_nll"] is None and by["chance"]["val_nll"] == 2.122
    assert "| val NLL |" in md and "| Classification, echo + vision | " in md
    line = paper_echo.nll_line(rows)
    assert "prior 2.122): vision 1.817, echo 1.991, echo + vision 1.784" in line
    assert "lowest: echo + vision, where the lowest test MAE is echo's" in line
    assert paper_echo.nll_line(paper_echo.echo_table({})[1]) is None
    assert line in paper_echo.write_echo(tmp_path, res)


def test_action_information_is_kept_and_stated(tmp_path, monkeypatch):
    """The stage computes each classification run's action information once per
    checkpoint (kept beside its evaluation) and the section states it."""
    import json

    from crjax.evaluate import heading

    calls = []

    def fake(run, data_dir):
        calls.append(run)
        return {"nll_true": 1.8, "nll_other": 1.9 if "rgb" in run else 1.8001,
                "gain": 0.1 if "rgb" in run else 0.0001, "samples": 10, "step": 5}

    monkeypatch.setattr(heading, "action_information", fake)
    res = {}
    for name, run in (("ego_cls", "rgb"), ("ego_echo_cls", "echo")):
        (tmp_path / run / "eval").mkdir(parents=True)
        res[name] = {**_result(np.full(10, 0.3)), "run": str(tmp_path / run), "step": 5}
    paper_echo.action_stage(res, tmp_path, lambda m: None)
    paper_echo.action_stage(res, tmp_path, lambda m: None)  # kept: nothing redone
    assert sorted(calls) == [str(tmp_path / "echo"), str(tmp_path / "rgb")]
    kept = json.loads((tmp_path / "rgb" / "eval" / paper_echo.ACTION_FILE).read_text())
    assert kept["gain"] == 0.1
    line = paper_echo.action_line(res)
    assert "vision 1.800 against 1.900 (gain +0.100); echo 1.800 against 1.800 (gain " \
           "+0.000)" in line
    res["ego_cls"]["step"] = 6  # another checkpoint: redone
    paper_echo.action_stage(res, tmp_path, lambda m: None)
    assert len(calls) == 3
    assert paper_echo.action_line({}) is None
