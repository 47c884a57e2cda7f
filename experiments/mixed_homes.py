"""Compact-preset homes as scene files, to mix into a gibson dataset (`crjax data --scenes`):
the transfer experiment's mixed training set.

    python experiments/mixed_homes.py OUT [--train 180] [--val 17] [--force]
    crjax data DATA --homes gibson --train 180 --val 18 --test 35 --scenes OUT/list.json

OUT gets one `.npz` per home (`crjax.scene.files.save_scene`) and list.json giving each
its split: the compact preset's own train and val seeds (`procedural_scenes`), so the
gibson test split stays the one every model is scored on.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from crjax.atomic import atomic_write_bytes
from crjax.scene.files import save_scene
from crjax.scene.procedural import procedural_scenes


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("--train", type=int, default=180)
    ap.add_argument("--val", type=int, default=17)
    ap.add_argument("--force", action="store_true", help="write into a non-empty OUT")
    args = ap.parse_args(argv)
    if args.out.exists() and any(args.out.iterdir()) and not args.force:
        print(f"{args.out} is not empty (--force to write into it)", file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    entries = []
    for split, n in (("train", args.train), ("val", args.val)):
        for k, scene in enumerate(procedural_scenes(split, n, (256, 256), homes="compact")):
            name = f"compact_{split}_{k:03d}"
            save_scene(scene, args.out / f"{name}.npz")
            entries.append({"file": f"{name}.npz", "name": name, "split": split})
    atomic_write_bytes(args.out / "list.json", json.dumps(entries, indent=1).encode())
    print(f"wrote {len(entries)} homes and {args.out / 'list.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
