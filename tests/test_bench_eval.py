"""`crjax.bench.eval`: its two decoding forms give the same logits, which are not zero."""
from crjax.bench.eval import bench_eval


def test_bench_eval_compares_equal_nonzero_outputs():
    (row,) = bench_eval(headings=(4,), repeats=1)
    assert row["headings"] == 4 and row["queries"] > 0
    assert row["repeated_q_per_s"] > 0 and row["factored_q_per_s"] > 0
    assert row["max_abs_logit"] > 0.1  # random heads: a real comparison, not 0 == 0
    assert row["max_abs_diff"] < 1e-5 * row["max_abs_logit"] + 1e-6
