"""The echolocation table: egocentric models that see (32 x 32 RGB), hear (the binaural
spectrogram of `crjax.echo.features`) or both, trained on the same egocentric walks and
scored on the same test frames, beside predicting 0, chance and the published paper's
figures (its final version; SoundSpaces on Matterport3D, classification only).

    md, rows = echo_table(res)        # res: the suite's results by run name
    lines = echo_lines(res)           # the comparisons, with paired bootstrap intervals,
                                      # and the classification runs' validation NLL
    action_stage(res, data_dir, say)  # each classification run's action information,
                                      # kept in runs/<name>/eval/ACTION_FILE
    md = write_echo(rep, res)         # report/echolocation.md and .csv; the section
"""
from __future__ import annotations

import json
from pathlib import Path

from crjax.atomic import atomic_write_bytes
from crjax.report.paper_tables import as_csv, compare, fmt

PUBLISHED_ECHO = {"rgb": dict(mae=0.64, rmse=0.86, within=0.33),
                  "echo": dict(mae=0.58, rmse=0.79, within=0.36)}
"""The final version's echolocation figures (classification; vision on the same data)."""

SENSES = (("rgb", "vision"), ("echo", "echo"), ("fused", "echo + vision"))
RUNS_BY_LOSS = {"Classification": ("ego_cls", "ego_echo_cls", "ego_fused_cls"),
                "Regression-L1": ("ego_l1", "ego_echo_l1", "ego_fused_l1")}
FIELDS = ("mae", "rmse", "within", "overestimate")
CLAIMS = (("Echo beats vision", 1, 0), ("Echo and vision beat echo alone", 2, 1),
          ("Echo and vision beat vision alone", 2, 0))
ACTION_FILE = "action_val.json"
"""In runs/<name>/eval/: `evaluate.heading.action_information` of a classification run."""


def _run_file(r: dict | None, *parts: str) -> Path | None:
    """The file `parts` in the run directory a test result came from (None without one)."""
    return None if r is None or "run" not in r else Path(r["run"]).joinpath(*parts)


def action_stage(res: dict, data_dir, say) -> dict:
    """{run: action information} of the egocentric classification runs evaluated in
    `res`, on the val split of `data_dir`, kept beside each run's evaluation and redone
    only for another checkpoint."""
    from crjax.atomic import atomic_write_bytes
    from crjax.evaluate.heading import action_information

    out = {}
    for name in RUNS_BY_LOSS["Classification"]:
        f = _run_file(res.get(name), "eval", ACTION_FILE)
        if f is None:
            continue
        old = json.loads(f.read_text()) if f.is_file() else None
        if old is None or old.get("step") != res[name].get("step"):
            say(f"action information of {name}")
            old = action_information(res[name]["run"], data_dir)
            atomic_write_bytes(f, (json.dumps(old, indent=1) + "\n").encode())
        out[name] = old
    return out


def action_line(res: dict) -> str | None:
    """The kept action information of the classification runs in words (None before
    any is kept)."""
    parts = []
    for (_, label), name in zip(SENSES, RUNS_BY_LOSS["Classification"], strict=True):
        f = _run_file(res.get(name), "eval", ACTION_FILE)
        if f is not None and f.is_file():
            a = json.loads(f.read_text())
            parts.append(f"{label} {a['nll_true']:.3f} against {a['nll_other']:.3f} "
                         f"(gain {a['gain']:+.3f})")
    if not parts:
        return None
    return ("Does the model use the next action? Validation NLL read at each frame's true "
            "next action against the other two actions' (Classification): "
            + "; ".join(parts) + ". A gain near 0: the same distribution whatever the "
            "agent does next.")


def _value(r: dict | None, key: str, field: str):
    v = None if r is None else (r.get(key) or {}).get(field)
    return None if v is None else float(v)


def final_val(r: dict | None) -> dict:
    """The last validation of the run a test result came from (its final.json's "val":
    loss, and for classification nll beside prior_nll, the label-frequency prior on the
    same points); {} where there is none."""
    f = _run_file(r, "final.json")
    if f is None or not f.is_file():
        return {}
    return json.loads(f.read_text()).get("val", {})


def echo_table(res: dict) -> tuple[str, list[dict]]:
    """(Markdown, rows): one row per loss and sense, then predicting 0 and chance on the
    same frames (from the first egocentric result that has them). val_nll: a
    classification run's validation NLL of the steps to a collision after the next
    action (`final_val`); the chance row carries the label-frequency prior's."""
    rows = []
    for loss, names in RUNS_BY_LOSS.items():
        for (sense, label), name in zip(SENSES, names, strict=True):
            pub = PUBLISHED_ECHO.get(sense, {}) if loss == "Classification" else {}
            rows.append({"row": name, "method": f"{loss}, {label}",
                         **{k: _value(res.get(name), "metrics", k) for k in FIELDS},
                         "val_nll": final_val(res.get(name)).get("nll"),
                         **{f"paper_{k}": pub.get(k) for k in FIELDS[:3]}})
    first = next((res[n] for names in RUNS_BY_LOSS.values() for n in names if n in res), None)
    prior = next((v["prior_nll"] for n in RUNS_BY_LOSS["Classification"]
                  if "prior_nll" in (v := final_val(res.get(n)))), None)
    for key, label in (("zero", "Predicting 0"), ("chance", "Chance (training mean)")):
        rows.append({"row": key, "method": label, **{k: _value(first, key, k) for k in FIELDS},
                     "val_nll": prior if key == "chance" else None,
                     **{f"paper_{k}": None for k in FIELDS[:3]}})
    head = ["| method | MAE | RMSE | % <= 0.25 m | overestimates | val NLL | paper MAE | "
            "paper RMSE | paper % <= t |", "|" + "---|" * 9]
    body = ["| " + " | ".join([x["method"], *(fmt(x[k]) for k in FIELDS + ("val_nll",)),
                               *(fmt(x[f"paper_{k}"]) for k in FIELDS[:3])]) + " |"
            for x in rows]
    return "\n".join(head + body), rows


def nll_line(rows: list[dict]) -> str | None:
    """The classification runs' validation NLL in words beside the MAE's ranking (None
    before any has one): the two can disagree, as they score different things."""
    by = {r["row"]: r for r in rows}
    have = [(label, by[n]) for (_, label), n in zip(SENSES, RUNS_BY_LOSS["Classification"],
                                                    strict=True)
            if by[n]["val_nll"] is not None]
    if not have:
        return None
    prior = by["chance"]["val_nll"]
    nll = ", ".join(f"{label} {fmt(r['val_nll'], 3)}" for label, r in have)
    best_nll = min(have, key=lambda lr: lr[1]["val_nll"])[0]
    scored = [(label, r) for label, r in have if r["mae"] is not None]
    best_mae = (f"the lowest test MAE is {min(scored, key=lambda lr: lr[1]['mae'])[0]}'s"
                if scored else "no test MAE is measured yet")
    return (f"Validation NLL of the steps to a collision after the next action "
            f"(Classification; the label-frequency prior {fmt(prior, 3)}): {nll}; lowest: "
            f"{best_nll}, where {best_mae}. The "
            f"NLL scores the distribution along the next action, the MAE the distance "
            f"function at the agent: its nearest obstacle in any direction, which an echo "
            f"hears and a 90-degree view may not show.")


def echo_lines(res: dict) -> list[str]:
    """The comparisons of the table in words (`paper_tables.compare`: which holds, the
    paired bootstrap interval of the MAE difference over the shared test frames)."""
    out = []
    for loss, names in RUNS_BY_LOSS.items():
        for what, a, b in CLAIMS:
            out.append(f"{what} ({loss}): {compare(res, names[a], names[b], '<')}.")
    return out


def write_echo(rep: Path, res: dict) -> str:
    """report/echolocation.md (the table and the comparisons) and echolocation.csv; the
    report's section in Markdown."""
    md, rows = echo_table(res)
    lines = echo_lines(res) + [x for x in (nll_line(rows), action_line(res)) if x is not None]
    text = md + "\n\n" + "\n".join(f"- {x}" for x in lines)
    atomic_write_bytes(Path(rep) / "echolocation.md", (text + "\n").encode())
    atomic_write_bytes(Path(rep) / "echolocation.csv", as_csv(rows).encode())
    return "## Echolocation (egocentric, the same walks and test frames)\n\n" + text
