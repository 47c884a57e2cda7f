"""The echolocation table: egocentric models that see (32 x 32 RGB), hear (the binaural
spectrogram of `crjax.echo.features`) or both, trained on the same egocentric walks and
scored on the same test frames, beside predicting 0, chance and the published paper's
figures (its final version; SoundSpaces on Matterport3D, classification only).

    md, rows = echo_table(res)        # res: the suite's results by run name
    lines = echo_lines(res)           # the comparisons, with paired bootstrap intervals
    md = write_echo(rep, res)         # report/echolocation.md and .csv; the section
"""
from __future__ import annotations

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


def _value(r: dict | None, key: str, field: str):
    v = None if r is None else (r.get(key) or {}).get(field)
    return None if v is None else float(v)


def echo_table(res: dict) -> tuple[str, list[dict]]:
    """(Markdown, rows): one row per loss and sense, then predicting 0 and chance on the
    same frames (from the first egocentric result that has them)."""
    rows = []
    for loss, names in RUNS_BY_LOSS.items():
        for (sense, label), name in zip(SENSES, names, strict=True):
            pub = PUBLISHED_ECHO.get(sense, {}) if loss == "Classification" else {}
            rows.append({"row": name, "method": f"{loss}, {label}",
                         **{k: _value(res.get(name), "metrics", k) for k in FIELDS},
                         **{f"paper_{k}": pub.get(k) for k in FIELDS[:3]}})
    first = next((res[n] for names in RUNS_BY_LOSS.values() for n in names if n in res), None)
    for key, label in (("zero", "Predicting 0"), ("chance", "Chance (training mean)")):
        rows.append({"row": key, "method": label, **{k: _value(first, key, k) for k in FIELDS},
                     **{f"paper_{k}": None for k in FIELDS[:3]}})
    head = ["| method | MAE | RMSE | % <= 0.25 m | overestimates | paper MAE | paper RMSE | "
            "paper % <= t |", "|" + "---|" * 8]
    body = ["| " + " | ".join([x["method"], *(fmt(x[k]) for k in FIELDS),
                               *(fmt(x[f"paper_{k}"]) for k in FIELDS[:3])]) + " |"
            for x in rows]
    return "\n".join(head + body), rows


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
    text = md + "\n\n" + "\n".join(f"- {x}" for x in echo_lines(res))
    atomic_write_bytes(Path(rep) / "echolocation.md", (text + "\n").encode())
    atomic_write_bytes(Path(rep) / "echolocation.csv", as_csv(rows).encode())
    return "## Echolocation (egocentric, the same walks and test frames)\n\n" + text
