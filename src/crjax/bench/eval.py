"""Evaluation decoding throughput: the remote model's point decoder queried at every
grid point and heading, as `crjax eval` does (32 headings a point), in two forms on the
same parameters and inputs, measured in the same run:

- `repeated` (the reference): `RemoteModel.decode` of the points repeated once per
  heading against the tiled headings, every hidden layer's full input multiplied anew
  for each (point, heading);
- `factored`: `models.pifu.decode_at_headings`, the heading-independent terms of each
  layer once per point, what the evaluation and prediction builders use.

Rows give queries (point x heading) per second, the speed-up, the largest absolute
difference of the logits (float rounding only) and, for scale, the largest logit (the
output heads get random weights: a fresh model's are 0). The decoder is the default one (256-D
features, MLP 512-256-128: the CPU- and paper-scale configs'); one call decodes a chunk
of the evaluation's size (8 frames, QUERY_CHUNK queries).

    python -m crjax.bench.eval
"""
from __future__ import annotations

import sys

from crjax.bench.util import median_time, table


def bench_eval(headings=(8, 32), repeats: int = 5) -> list[dict]:
    import jax
    import jax.numpy as jnp
    import numpy as np

    from crjax.evaluate.frames import EVAL_BATCH
    from crjax.evaluate.infer import QUERY_CHUNK
    from crjax.models import ModelConfig, RemoteModel, init_params, make_model
    from crjax.models.pifu import decode_at_headings

    cfg = ModelConfig(kind="remote", base_width=16)
    model = make_model(cfg)
    rng = np.random.default_rng(0)

    def random_head(path, x):  # output heads start at 0: give them weights to compare
        head = any(getattr(k, "key", "").startswith("head") for k in path)
        return jnp.asarray(rng.normal(0, 0.1, x.shape), x.dtype) if head else x

    variables = jax.tree_util.tree_map_with_path(
        random_head, init_params(cfg, jax.random.key(0), (64, 64)))
    B, size = EVAL_BATCH, (64, 64)
    feats = jnp.asarray(rng.normal(size=(B, 16, 16, cfg.fpn_dim)), jnp.float32)
    rows = []
    for A in headings:
        P = QUERY_CHUNK // (B * A)
        pixel = jnp.asarray(rng.uniform(0, 64, (B, P, 2)), jnp.float32)
        depth = jnp.asarray(rng.uniform(0.5, 5.5, (B, P)), jnp.float32)
        hd = jnp.asarray(np.linspace(-np.pi, np.pi, A, endpoint=False), jnp.float32)

        @jax.jit
        def repeated(v, f, p, d):
            rep = lambda x: jnp.repeat(x, A, axis=1)  # noqa: E731, B023 (traced in this iteration)
            return model.apply(v, f, rep(p), jnp.tile(hd, (B, P)), rep(d), size,  # noqa: B023 (traced in this iteration)
                               method=RemoteModel.decode)["logits"]

        @jax.jit
        def factored(v, f, p, d):
            return decode_at_headings(v, cfg, f, p, hd, d, size)["logits"]  # noqa: B023 (traced in this iteration)

        outs = {}
        times = {}
        for name, fn in (("repeated", repeated), ("factored", factored)):
            outs[name] = fn(variables, feats, pixel, depth).block_until_ready()
            times[name] = median_time(
                lambda: fn(variables, feats, pixel, depth).block_until_ready(), repeats)  # noqa: B023 (timed in this iteration)
        q = B * P * A
        rows.append({"headings": A, "queries": q,
                     "repeated_q_per_s": q / times["repeated"],
                     "factored_q_per_s": q / times["factored"],
                     "speedup": times["repeated"] / times["factored"],
                     "max_abs_diff": float(jnp.abs(outs["repeated"] - outs["factored"]).max()),
                     "max_abs_logit": float(jnp.abs(outs["repeated"]).max())})
    return rows


def main(argv=None) -> int:
    from crjax.hostflags import set_xla_flags

    set_xla_flags()
    rows = bench_eval()
    print(table(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
