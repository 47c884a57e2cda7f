#!/usr/bin/env bash
# `make bench` on a machine with a GPU and no network, as one short prepared run: the walk
# (both forms of its step), the renderer and training (CPU-scale and paper-scale remote
# models), each also measured on the same machine's CPU where JAX's backend is a GPU
# (crjax.bench.backends: goals walks >= 50x, rendering at 64 x 64 >= 10x the CPU, input
# < 5 % of training). The multi-process and decoding sections are the CPU's; pass
# `--sections ...` to choose others.
#
# What the machine lacks from PyPI goes along as wheels in out/wheels (made here, where
# there is a network, for the GPU machine's Python 3.12):
#   python3 -m pip download --no-deps --only-binary=:all: --python-version 3.12 \
#     --platform manylinux_2_28_x86_64 --platform any -d out/wheels \
#     "trimesh>=4.5,<5.3" "embreex>=2.17,<5" "tensorboardX>=2.6,<3"
# Run from the repository root:  bash experiments/gpu/run_bench.sh [bench options]
# Writes $OUT/bench.json and $OUT/bench.txt ($OUT: out/gpu unless set) with the Python
# $PY (python3 unless set), which must hold JAX, flax, optax and orbax already.
set -euo pipefail
OUT=${OUT:-out/gpu}
PY=${PY:-python3}
mkdir -p "$OUT"
# the wheels go into a folder of their own, not into the image's environment
DEPS=${TMPDIR:-/tmp}/crjax-deps
if compgen -G "out/wheels/*.whl" > /dev/null && \
    ! "$PY" -c "import trimesh, embreex, tensorboardX" 2> /dev/null; then
  "$PY" -m pip install --quiet --no-index --no-deps --target "$DEPS" out/wheels/*.whl
fi
export PYTHONPATH="$PWD/src:$DEPS${PYTHONPATH:+:$PYTHONPATH}"
command -v nvidia-smi > /dev/null && nvidia-smi -L | tee "$OUT/gpu.txt"
"$PY" - <<'PY' | tee "$OUT/versions.txt"
import importlib.metadata as m
for name in ("jax", "jaxlib", "flax", "optax", "orbax-checkpoint", "numpy", "trimesh", "embreex"):
    try:
        print(name, m.version(name))
    except m.PackageNotFoundError:
        print(name, "missing")
PY
sections=(--sections walk render train)
case " $* " in *" --sections "*) sections=();; esac
"$PY" -m crjax.bench --quick "${sections[@]}" --out "$OUT/bench.json" "$@" 2>&1 \
  | tee "$OUT/bench.txt"
