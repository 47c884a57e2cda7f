"""Evaluation core: the evaluation grid and its ground truth (`grid`), decoding model
outputs into distance functions and floorplans (`decode`), the metrics with exact
test-set accumulation (`metrics`), the supervised and simulated-depthmap baselines
(`baselines`), and evaluating a trained run (`run.evaluate_run`, `crjax eval`, in steps:
`runs`, `frames`, `calibrate`, `infer`, `score`) or the depthmap baseline
(`depthmap.evaluate_depthmap`), with tables (`tables`). See each module's docstring for
conventions."""
from crjax.datasets.grid import (
    DEFAULT_GRID,
    coverage,
    eval_grid,
    frame_points,
    frame_targets,
    grid_cell,
    project_grid,
)

from .decode import (
    STEP,
    choose_epsilon,
    choose_threshold,
    df_from_distribution,
    df_from_floorplan,
    df_from_regression,
    first_step,
    floorplan_from_df,
    headings,
)
from .depthmap import depthmap_frame, evaluate_depthmap
from .frames import eval_frames
from .metrics import (
    DEFAULT_WITHIN,
    Accumulator,
    batch_sums,
    chance_baseline,
    df_from_sums,
    df_metrics,
    df_sums,
    floorplan_counts,
    floorplan_iou,
    frame_iou,
    iou_from_counts,
    mean_frame_iou,
)
from .run import evaluate_run
from .runs import EvalError, load_run
from .tables import format_table

__all__ = [
    "STEP", "choose_epsilon", "choose_threshold", "df_from_distribution", "df_from_floorplan",
    "df_from_regression", "first_step", "floorplan_from_df", "headings",
    "DEFAULT_GRID", "coverage", "eval_grid", "frame_points", "frame_targets", "grid_cell",
    "project_grid",
    "DEFAULT_WITHIN", "Accumulator", "batch_sums", "chance_baseline", "df_from_sums",
    "df_metrics", "df_sums", "floorplan_counts", "floorplan_iou", "frame_iou",
    "iou_from_counts", "mean_frame_iou",
    "EvalError", "depthmap_frame", "eval_frames", "evaluate_depthmap", "evaluate_run",
    "format_table", "load_run",
]
