"""experiments/transfer_table.py on evaluations made up here: one row per run and test
data (the run's own split and the others' files, by name), the MAE over predicting 0
and over another run's on the same frames, with hand-computed ratios."""
import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments"))
import transfer_table  # noqa: E402


def _eval(run: Path, name: str, step: int, err: list, zero: list):
    (run / "eval").mkdir(parents=True, exist_ok=True)
    n = len(err)
    ev = {"step": step, "frames": n, "metrics": {"mae": sum(err) / n, "iou": 0.4},
          "zero": {"mae": sum(zero) / n}, "chance": {"mae": 0.3},
          "per_frame": {"abs_err": err, "count": [1] * n, "zero_abs_err": zero,
                        "all_free_iou": [0.35] * n}}
    (run / "eval" / name).write_text(json.dumps(ev))


def test_rows_and_ratios(tmp_path, capsys):
    short, long = tmp_path / "cls", tmp_path / "budget_24000"
    _eval(short, "test_metrics.json", 3000, [0.2, 0.2, 0.2, 0.2], [0.25] * 4)
    _eval(short, "test_metrics@compact_choices@noise.json", 3000, [0.1] * 4, [0.1] * 4)
    _eval(long, "test_metrics@compact_choices@noise.json", 24000, [0.05] * 4, [0.2] * 4)
    assert list(transfer_table.evaluations(short)) == [transfer_table.SELF, "compact"]
    assert transfer_table.main([str(long), "--against", str(short)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("| run | steps | test data |") and len(lines) == 2 + 3
    own, compact, longer = lines[2:]
    # constant per-frame errors: the bootstrap interval is the ratio itself
    assert "| cls | 3000 | (trained on) | 4 | 0.200 | 0.250 | 0.300 | 0.80 [0.80, 0.80] |" in own
    assert compact.startswith("| cls | 3000 | compact |") and compact.endswith("| - |")
    assert longer.startswith("| budget_24000 | 24000 | compact |")
    assert longer.endswith("| 0.25 [0.25, 0.25] | 0.400 | 0.350 | 0.50 [0.50, 0.50] |")
    with pytest.raises(SystemExit, match="holds no evaluation"):
        transfer_table.main([str(tmp_path / "none")])
