"""How trained runs score on the test splits they were evaluated on: their own and any
other dataset's (`crjax eval --workdir RUN --data OTHER`), as one Markdown table.

    .venv/bin/python experiments/transfer_table.py RUN [RUN ...] [--against RUN]

One row per run and evaluation file in RUN/eval (`test_metrics.json`, the run's own test
split, and `test_metrics@<data>_choices@<calibration data>.json`, another dataset's, with
the decoding choices of the run's own validation split): the optimiser steps, the DF MAE
beside predicting 0 and chance on the same frames, the MAE over predicting 0's with its
paired 95 % bootstrap interval over frames, and the floor IoU beside calling every point
free. With `--against RUN`, each other run's MAE over that run's on the same evaluation
file and frames (e.g. a longer run over a shorter one: below 1 where budget helps),
again with a paired interval. Reads the evaluations only; trains and evaluates nothing.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from crjax.evaluate.metrics import paired_bootstrap_ratio

SELF = "(trained on)"
"""The label of a run's evaluation on its own training dataset's test split."""


def evaluations(run: Path) -> dict[str, dict]:
    """{label of the test data: the evaluation} of one run: SELF for its training
    dataset's test split, and the other datasets' names (`test_metrics@NAME_choices@CAL.json`
    -> NAME)."""
    out = {}
    for f in sorted((run / "eval").glob("test_metrics*.json")):
        tag = f.stem.partition("@")[2]
        out[tag.split("_choices@")[0] if tag else SELF] = json.loads(f.read_text())
    return out


def _ratio(a: dict, b: dict, key_a: str = "abs_err", key_b: str = "abs_err") -> str:
    pa, pb = a["per_frame"], b["per_frame"]
    if len(pa[key_a]) != len(pb[key_b]):
        return "- (different frames)"
    ci = paired_bootstrap_ratio(pa[key_a], pa["count"], pb[key_b], pb["count"])
    return f"{ci['ratio']:.2f} [{ci['lo']:.2f}, {ci['hi']:.2f}]"


def rows(runs: list[Path], against: Path | None) -> list[str]:
    head = ("| run | steps | test data | frames | DF MAE | predicting 0 | chance | "
            "/ predicting 0 | floor IoU | all free |" + (" / against |" if against else ""))
    out = [head, "|" + "---|" * (head.count("|") - 1)]
    base = evaluations(against) if against else {}
    for run in runs:
        for data, ev in evaluations(run).items():
            m, pf = ev["metrics"], ev["per_frame"]
            free = sum(pf["all_free_iou"]) / max(len(pf["all_free_iou"]), 1)
            cells = [run.name, str(ev["step"]), data, str(ev["frames"]), f"{m['mae']:.3f}",
                     f"{ev['zero']['mae']:.3f}", f"{ev['chance']['mae']:.3f}",
                     _ratio(ev, ev, key_b="zero_abs_err"), f"{m['iou']:.3f}", f"{free:.3f}"]
            if against:
                cells.append(_ratio(ev, base[data]) if data in base and run != against
                             else "-")
            out.append("| " + " | ".join(cells) + " |")
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--against", type=Path, default=None,
                    help="a run to set every other's MAE against, per test data")
    args = ap.parse_args(argv)
    for r in args.runs + ([args.against] if args.against else []):
        if not list((r / "eval").glob("test_metrics*.json")):
            sys.exit(f"{r} holds no evaluation (run `crjax eval --workdir {r}` first)")
    runs = args.runs if args.against is None or args.against in args.runs else \
        [args.against] + args.runs
    print("\n".join(rows(runs, args.against)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
