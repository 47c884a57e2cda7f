"""Cross-domain evaluation (`evaluate.domain`): a run evaluated on homes it was not trained
on, with its decoding choices made on its own data, filed beside its own result; and the
datasets it must refuse."""
import json
import shutil

import pytest

from crjax.config import AgentConfig, WalkConfig
from crjax.datasets import dataset
from crjax.evaluate.run import evaluate_run
from crjax.evaluate.runs import EvalError
from helpers import eval_data, shared_remote_run

EVAL = dict(frames=4, grid=8, headings=2, progress=False)


@pytest.fixture(scope="module")
def run_and_data(tmp_path_factory):
    own = eval_data(tmp_path_factory)
    run = tmp_path_factory.mktemp("domain") / "run"
    shutil.copytree(shared_remote_run(tmp_path_factory), run)
    other = tmp_path_factory.mktemp("domain") / "compact_homes"
    dataset.generate(other, splits={"train": 1, "val": 1, "test": 1}, grid=(96, 96),
                     config=WalkConfig(steps=120, walks_per_scene=2), homes="compact",
                     progress=False)
    return run, own, other


def test_foreign_test_split_scored_with_the_runs_own_choices(run_and_data):
    run, own, other = run_and_data
    home = evaluate_run(run, own, **EVAL)
    away = evaluate_run(run, other, calibration_data=own, **EVAL)
    assert not home["foreign"] and away["foreign"]
    # the choices and the chance constant come from the run's own data: the same as at home
    assert away["calibration"]["reused"]
    assert away["calibration"]["epsilon"] == home["calibration"]["epsilon"]
    assert away["chance"]["train_mean"] == home["chance"]["train_mean"]
    assert away["dataset_fingerprint"] != home["dataset_fingerprint"]
    # filed beside the run's own result, which stays
    kept = json.loads((run / "eval" / "test_metrics.json").read_text())
    assert kept["dataset_fingerprint"] == home["dataset_fingerprint"]
    saved = json.loads((run / "eval" / f"test_metrics@compact_homes_choices@{own.name}.json")
                       .read_text())
    assert saved["metrics"]["mae"] == away["metrics"]["mae"]
    # by default the choices come from where the run was trained from: the same file
    again = evaluate_run(run, other, **EVAL)
    assert again["calibration_data"] == str(own) and again["per_frame"] == away["per_frame"]
    # with the other dataset itself: choices made on its own splits, and the run's result
    # (as the suite scores its noise-free runs on the noisy test frames)
    alone = evaluate_run(run, other, calibration_data=other, **EVAL)
    assert not alone["calibration"]["reused"] and alone["calibration_data"] == str(other)
    kept = json.loads((run / "eval" / "test_metrics.json").read_text())
    assert kept["dataset_fingerprint"] == alone["dataset_fingerprint"]


def test_a_run_whose_training_data_is_not_found_asks_for_it(run_and_data, tmp_path):
    run, own, other = run_and_data
    moved = tmp_path / "moved_run"
    shutil.copytree(run, moved)
    (moved / "trained_on.json").write_text(json.dumps({"data_dir": str(tmp_path / "gone")}))
    with pytest.raises(EvalError, match=r"not the dataset .* was trained on, and that "
                                        r"dataset is not where the run found it .*gone.*"
                                        r"--calibration-data"):
        evaluate_run(moved, other, **EVAL)
    (moved / "trained_on.json").unlink()
    with pytest.raises(EvalError, match="not recorded"):
        evaluate_run(moved, other, **EVAL)
    assert evaluate_run(moved, own, **EVAL)["foreign"] is False  # at home it needs nothing


def test_refuses_another_agent_and_a_wrong_own_dataset(run_and_data, tmp_path):
    run, own, other = run_and_data
    wide = tmp_path / "wide_agent"
    dataset.generate(wide, splits={"train": 1, "val": 1, "test": 1}, grid=(96, 96),
                     config=WalkConfig(steps=120, walks_per_scene=2,
                                       agent=AgentConfig(radius=0.25)), progress=False)
    with pytest.raises(EvalError, match="agent radius is 0.25, the run's training data's 0.18"):
        evaluate_run(run, wide, calibration_data=own, **EVAL)
    with pytest.raises(EvalError, match="not the dataset .* was trained on"):
        evaluate_run(run, wide, calibration_data=other, **EVAL)


def test_versus_baselines_states_ratios_and_differences_with_intervals():
    from crjax.evaluate.versus import versus_baselines

    # hand-worked: every frame's error is half of predicting 0's and a quarter of
    # chance's, its IoU 0.1 above calling everything free, so every resample agrees
    pf = {"abs_err": [1.0, 3.0, 2.0], "count": [10, 30, 20], "zero_abs_err": [2.0, 6.0, 4.0],
          "chance_abs_err": [4.0, 12.0, 8.0], "iou": [0.5, 0.7, None],
          "all_free_iou": [0.4, 0.6, 0.3]}
    line = versus_baselines({"per_frame": pf})
    assert line.startswith("DF MAE / predicting 0 = 0.50 [0.50, 0.50], / chance = 0.25 "
                           "[0.25, 0.25]; floor IoU minus calling everything free = "
                           "+0.100 [+0.100, +0.100] (on 2 frames)"), line
    assert line.endswith("over 3 frames)")
    ego = {k: v for k, v in pf.items() if "iou" not in k}
    assert "IoU" not in versus_baselines({"per_frame": ego})
    assert versus_baselines({"metrics": {}}) == ""
