"""`report.paper_decoding`: the decoding chosen on validation against the simulated
depthmap on the same frames and grid, on decode rules and a depthmap made up here
(constant per-frame errors, so the paired interval is the ratio itself)."""
import pytest

from crjax.report import paper_decoding as pd


def _rules(paper_err, mean_err, chosen, frames=4, grid=32):
    def rule(e):
        return {"mae": e, "per_frame": {"abs_err": [e * 10] * frames, "count": [10] * frames}}

    return {"rules": {"paper": rule(paper_err), "mean over headings": rule(mean_err)},
            "chosen": chosen, "frames": frames, "grid": grid, "seed": 0}


def _depthmap(err, frames=4, grid=32):
    return {"frames": frames, "grid": grid, "seed": 0,
            "per_frame": {"abs_err": [err * 10] * frames, "count": [10] * frames}}


def test_the_chosen_rule_over_the_depthmap_and_the_goal():
    dm = _depthmap(0.20)
    rules = _rules(0.19, 0.16, "mean over headings")
    ci = pd.chosen_ratio(rules, dm)
    assert ci["ratio"] == pytest.approx(0.8) and ci["lo"] == pytest.approx(0.8)
    assert pd.chosen_cell(rules, dm) == "mean over headings: 0.80 [0.80, 0.80]"
    assert pd.chosen_cell(_rules(0.19, 0.16, "paper"), dm) == "paper: 0.95 [0.95, 0.95]"
    # not comparable: other frames or grid, or no per-frame errors
    assert pd.chosen_ratio(rules, _depthmap(0.2, grid=16)) is None
    assert pd.chosen_ratio(rules, _depthmap(0.2, frames=8)) is None
    assert pd.chosen_cell({"rules": {"paper": {"mae": 0.2}}}, dm) == "-"
    detail = {3000: {"rules": _rules(0.21, 0.20, "paper"), "depthmap": dm},
              24000: {"rules": rules, "depthmap": dm}}
    line = pd.goal_line(detail)
    assert line.startswith("At the largest budget (24000 steps) the decoding chosen on "
                           "validation (mean over headings) reaches test DF MAE 0.160 m "
                           "against 0.200 for the simulated depthmap on the same 4 frames")
    assert "0.80x" in line and line.endswith("(at most 0.9x, the model sees past the "
                                             "visible floor) holds.")
    detail[24000]["rules"] = _rules(0.19, 0.185, "mean over headings")
    assert pd.goal_line(detail).endswith("does NOT hold.")  # 0.925x
    assert pd.goal_line({}) is None
    assert pd.goal_line({3000: {"rules": rules, "depthmap": None}}) is None
