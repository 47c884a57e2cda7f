"""The plan of the reproduction suite (`crjax.report.paper`): the runs of Table 1 and
the egocentric table with the published numbers beside them, the scales (which configs,
which evaluation grid), the three datasets each scale generates, and the configs the runs
train from (`load_config`, shrunk for the tiny smoke test)."""
from __future__ import annotations

import dataclasses
from pathlib import Path

# published numbers (final version, Table 1 and the egocentric table)
PUBLISHED = {
    "cls_noangle": dict(mae=0.16, rmse=0.31, within=0.77, iou=0.49),
    "l1_noangle": dict(mae=0.25, rmse=0.38, within=0.66, iou=0.47),
    "cls": dict(mae=0.11, rmse=0.21, within=0.83, iou=0.47),
    "l1": dict(mae=0.13, rmse=0.24, within=0.79, iou=0.45),
    "free_space": dict(mae=0.13, rmse=0.23, within=0.82, iou=0.52),
    "cls_nonoise": dict(mae=0.10, rmse=0.20, within=0.86, iou=0.54),
    "l1_nonoise": dict(mae=0.11, rmse=0.22, within=0.83, iou=0.49),
    "supervised": dict(mae=0.08, rmse=0.19, within=0.90, iou=0.66),
    "depthmap": dict(mae=0.09, rmse=0.20, within=0.87, iou=0.57),
    "depth_pred": dict(mae=0.16, rmse=0.32, within=0.75, iou=0.27),
    "ego_cls": dict(mae=0.58, rmse=0.79, within=0.36, overestimate=0.60),
    "ego_l1": dict(mae=0.96, rmse=1.14, within=0.20, overestimate=0.90),
}


PUBLISHED_CHANCE_MAE = 0.32


@dataclasses.dataclass(frozen=True)
class Run:
    name: str
    config: str  # file in experiments/configs/<scale>/
    data: str  # dataset key
    method: str
    angle: str
    noise: str


RUNS = (  # in the order they are trained (the most telling first, for partial runs)
    Run("cls", "remote_classification.json", "noise", "Classification", "yes", "yes"),
    Run("l1", "remote_regression_l1.json", "noise", "Regression-L1", "yes", "yes"),
    Run("cls_noangle", "remote_classification_noangle.json", "noise", "Classification", "no",
        "yes"),
    Run("cls_nonoise", "remote_classification.json", "nonoise", "Classification", "yes", "no"),
    Run("free_space", "remote_free_space.json", "noise", "Free-Space", "no", "yes"),
    Run("supervised", "supervised.json", "nonoise", "Supervised", "-", "no"),
    Run("l1_noangle", "remote_regression_l1_noangle.json", "noise", "Regression-L1", "no", "yes"),
    Run("l1_nonoise", "remote_regression_l1.json", "nonoise", "Regression-L1", "yes", "no"),
    Run("l2", "remote_regression_l2.json", "noise", "Regression-L2", "yes", "yes"),
    Run("l2_noangle", "remote_regression_l2_noangle.json", "noise", "Regression-L2", "no", "yes"),
    Run("depth_pred", "depth_prediction.json", "nonoise", "Predicted depthmap", "-", "no"),
)


EGO_RUNS = (
    Run("ego_cls", "egocentric_classification.json", "ego", "Classification", "-", "yes"),
    Run("ego_l1", "egocentric_regression_l1.json", "ego", "Regression-L1", "-", "yes"),
    # the final version's echolocation, and echoes with vision (`paper_echo`)
    Run("ego_echo_cls", "egocentric_echo_classification.json", "ego", "Classification, echo",
        "-", "yes"),
    Run("ego_fused_cls", "egocentric_fused_classification.json", "ego",
        "Classification, echo + vision", "-", "yes"),
    Run("ego_echo_l1", "egocentric_echo_regression_l1.json", "ego", "Regression-L1, echo",
        "-", "yes"),
    Run("ego_fused_l1", "egocentric_fused_regression_l1.json", "ego",
        "Regression-L1, echo + vision", "-", "yes"),
)


TABLE1_ORDER = ("cls_noangle", "l1_noangle", "l2_noangle", "cls", "l1", "l2", "free_space",
                "cls_nonoise", "l1_nonoise", "supervised", "depthmap", "depth_pred")


@dataclasses.dataclass(frozen=True)
class Scale:
    """configs: the folder of experiments/configs/ the runs' configs come from (tiny
    shrinks the cpu ones); grid: the evaluation grid (n x n), which is also the
    supervised model's output size at this scale; base: the name of the scale in
    SCALES; steps_factor: every run's steps (and so its schedule) this many times its
    config's (a budget-scaled suite, `scaled`)."""
    configs: str
    grid: int
    base: str
    steps_factor: int = 1


SCALES = {"cpu": Scale("cpu", 64, "cpu"), "paper": Scale("paper", 64, "paper"),
          "tiny": Scale("cpu", 16, "tiny")}


def scaled(scale: str, factor: int) -> str:
    """The name of `scale` with every run's steps `factor` times its config's:
    "cpu-x8" for ("cpu", 8); `scale` itself for factor 1."""
    return scale if int(factor) == 1 else f"{scale}-x{int(factor)}"


def get_scale(name: str) -> Scale:
    """The Scale of a name of SCALES or of `scaled`; ValueError naming the known ones."""
    base, sep, factor = name.partition("-x")
    if base not in SCALES or (sep and not (factor.isdigit() and int(factor) > 1)):
        raise ValueError(f"scale must be one of {', '.join(SCALES)}, or one of them with a "
                         f"step factor above 1 such as 'cpu-x8' (got {name!r})")
    return dataclasses.replace(SCALES[base], steps_factor=int(factor or 1))


def _configs_dir(scale: str) -> Path:
    from crjax.train.config import configs_dir

    return configs_dir() / get_scale(scale).configs


def check_scale(scale: str, grid: int | None) -> int:
    """The evaluation grid of a suite at `scale` (`grid`, default the scale's own);
    ValueError naming the mismatch, before anything is trained, if a run's model cannot
    be evaluated on it (the supervised model predicts its own out_size x out_size grid)."""
    n = get_scale(scale).grid if grid is None else int(grid)
    for r in RUNS + EGO_RUNS:
        cfg = load_config(r, scale)
        if cfg.task == "supervised" and cfg.model_config().out_size != n:
            size = cfg.model_config().out_size
            raise ValueError(f"the supervised model of scale {scale!r} predicts a {size} x "
                             f"{size} floorplan; evaluate the suite with grid={size} (got "
                             f"grid={n}); leave --grid out to use the scale's own")
    return n


def data_specs(scale: str, homes: str = "gibson") -> dict:
    from crjax.config import AgentConfig, WalkConfig

    if get_scale(scale).base == "tiny":
        kw = dict(splits={"train": 3, "val": 1, "test": 1}, grid=(96, 96), homes=homes)
        walk = dict(steps=120, walks_per_scene=2)
    else:
        kw = dict(splits={"train": 360, "val": 35, "test": 35}, homes=homes)
        walk = {}
    return {"noise": dict(kw, config=WalkConfig(**walk)),
            "nonoise": dict(kw, config=WalkConfig(agent=AgentConfig(noise="none"), **walk)),
            "ego": dict(kw, config=WalkConfig.egocentric(**walk))}


def _tiny(cfg):
    """The smoke-test version of a config: a tiny network, a few steps."""
    from crjax.train.config import TrainConfig

    d = cfg.to_dict()
    m = d["model"]
    m.update(base_width=4, stage_sizes=[1] * len(m["stage_sizes"]), fpn_dim=8, mlp=[16, 16],
             embed_dim=16, decoder_channels=8)
    if cfg.task == "supervised":
        m["out_size"] = 16
    d.update(steps=3, batch_frames=4, points_per_frame=8, checkpoint_every=3,
             eval_every=100, log_every=1, val_frames=4)
    return TrainConfig.from_dict(d)


def load_config(run: Run, scale: str):
    """The config of `run` at `scale`: its file, shrunk at the tiny scale, with its steps
    times the scale's steps_factor (the warm-up and cosine schedule are fractions of
    the steps, so they stretch with it)."""
    from crjax.train.config import TrainConfig

    s = get_scale(scale)
    cfg = TrainConfig.load(_configs_dir(scale) / run.config)
    cfg = _tiny(cfg) if s.base == "tiny" else cfg
    return cfg if s.steps_factor == 1 else dataclasses.replace(
        cfg, steps=cfg.steps * s.steps_factor)


def select_runs(names: tuple[str, ...] | None) -> tuple[Run, ...]:
    """The runs to train, in training order (`RUNS[:6]`, the egocentric ones, the rest);
    names: a subset of their names (None: all). Unknown names are refused, listing the
    known ones, and so is a subset without the main run "cls"."""
    order = RUNS[:6] + EGO_RUNS + RUNS[6:]
    if names is None:
        return order
    known = [r.name for r in order]
    bad = [n for n in names if n not in known]
    if bad:
        raise ValueError(f"unknown run(s) {', '.join(bad)}; the suite's runs are "
                         f"{', '.join(known)}")
    if "cls" not in names:
        raise ValueError("runs must include 'cls', the main run the budget study, "
                         "topography and figures build on")
    return tuple(r for r in order if r.name in names)
