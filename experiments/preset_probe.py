"""How the procedural generator's knobs move the evaluation-square statistics, above all
the simulated depthmap's DF MAE over chance (Gibson: 0.09 / 0.32 = 0.28).

    .venv/bin/python experiments/preset_probe.py OUT [VARIANT ...]

Each variant is the gibson preset with some `HomeStyle` fields changed (`VARIANTS`),
registered as a preset under its own name for this process only; for each it writes a
small dataset (8 train, 16 test homes, the default walks) to OUT/<variant> and prints the
test split's `crjax stats` over 128 frames. A probe, not the suite: small samples (the
gibson preset's depthmap ratio is 0.56 here, 0.52 over the suite's 35 test homes).
"""
import dataclasses
import sys
import time
from pathlib import Path

from crjax.hostflags import set_xla_flags

set_xla_flags(2)

from crjax.report import stats  # noqa: E402
from crjax.datasets.dataset import generate  # noqa: E402
from crjax.scene import procedural  # noqa: E402

OPEN = dict(room_area=(25.0, 45.0), rooms=(3, 6), open_plan=1.0, hall=0.0)
VARIANTS = {
    "gibson": {},
    "big_open": OPEN,
    "big_open_free_standing": {**OPEN, "free_standing": 0.6},
    "free_standing": dict(free_standing=0.6),
    "fill_0.5": dict(fill=0.5),
    "compact_furniture": dict(programs="compact", free_standing=0.35),
    "cluttered": dict(programs="compact", free_standing=0.8),
    "cluttered_open": {**OPEN, "programs": "compact", "free_standing": 0.8},
    "merged_rooms": dict(open_plan=1.0, open_min=1.0,
                         open_kinds=("living", "kitchen", "hall", "study", "bedroom")),
    "wide_doors": dict(door_width=(1.6, 2.4)),
    "few_rooms": dict(rooms=(2, 4)),
}
KEYS = ("free", "chance_mae", "occluded_free", "visible_free", "depthmap_mae",
        "depthmap_chance")


def main(out: str, names: list[str]) -> None:
    base = procedural.PRESETS["gibson"]
    print("variant | " + " | ".join(KEYS))
    for name in names or list(VARIANTS):
        procedural.PRESETS[name] = dataclasses.replace(base, name=name, **VARIANTS[name])
        t = time.time()
        d = generate(Path(out) / name, splits={"train": 8, "test": 16}, homes=name,
                     progress=False)
        s = stats.dataset_stats(d, splits=["test"], frames=128, progress=False)["test"]
        print(f"{name} | " + " | ".join(f"{s[k]:.3f}" for k in KEYS)
              + f"  ({time.time() - t:.0f} s)", flush=True)


if __name__ == "__main__":
    if len(sys.argv) < 2:
        raise SystemExit(__doc__)
    main(sys.argv[1], sys.argv[2:])
