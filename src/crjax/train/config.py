"""`TrainConfig`: everything that determines a training run, frozen and validated.

A run is a pure function of its config and dataset: the model (`crjax.models`
`ModelConfig`), the camera the frames are rendered with on the fly, the label geometry
(`crjax.datasets.replay.ReplayConfig`), the optimiser schedule, the augmentations and the seed.
Configs are JSON files; the shipped ones are package data (`configs_dir()`, which
`experiments/configs` links to in the repository); `TrainConfig.from_dict` rejects
unknown fields and invalid values with a `ConfigError` that names the field.
"""
from __future__ import annotations

import dataclasses
import json
import math
from importlib import resources
from pathlib import Path
from typing import Any

from ..checks import build, checker, fields_of
from ..config import CameraConfig, ConfigError


def configs_dir() -> Path:
    """The folder of the shipped training configs (`cpu/`, `paper/`), package data, so it
    is found in any installation (the repository's experiments/configs links to it)."""
    return Path(str(resources.files("crjax").joinpath("data", "configs")))


TASKS = ("remote", "egocentric", "supervised", "depth")
LOSSES = {
    "remote": ("classification", "regression_l1", "regression_l2", "free_space"),
    "egocentric": ("classification", "regression_l1", "regression_l2"),
    # the strongly supervised encoder-decoder baseline (the paper's upper bound): a
    # dense floorplan BCE against ground truth (`crjax.models.losses.floorplan_bce`)
    "supervised": ("floorplan",),
    # the monocular depth network of the predicted-depthmap baseline: L1 on log depth
    # against the renderer's depth of the frame (`crjax.models.losses.depth_l1`)
    "depth": ("depth_l1",),
}
# the paper's camera: forward facing (pitch 0), 1.5 m above the floor, 90 degree field of
# view. Its floor is in view from 1.5 m ahead, so the 4 m x 4 m label / evaluation square
# starts there (REMOTE_REPLAY: forward 1.5 .. 5.5 m, left -2 .. 2 m; 98 % of it projects
# into the image). A pitched camera sees more floor per pixel but renders about 4x slower.
REMOTE_CAMERA = CameraConfig(width=64, height=64, hfov_deg=90.0, height_m=1.5, pitch_deg=0.0)
REMOTE_REPLAY = {"cap": 10, "square_near": 1.5, "square_size": 4.0}
EGOCENTRIC_CAMERA = CameraConfig(width=32, height=32, hfov_deg=90.0, height_m=1.5, pitch_deg=0.0)


STEP_FIELDS = ("task", "loss", "model", "camera", "grad_clip")
"""The `TrainConfig` fields the compiled train and eval steps (and the state's shapes)
are built from (`crjax.train.memo.cached(fields=...)`); the schedule enters the train
step as an operand (`crjax.train.step.schedule_params`), the batch by its shapes. So
runs that differ only in schedule, length, seed, bookkeeping or batch share one
compilation."""
EVAL_FIELDS = ("task", "loss", "model", "camera", "replay")
"""The fields the evaluation's compiled functions read (`crjax.evaluate`)."""
BATCH_FIELDS = EVAL_FIELDS + ("batch_frames", "points_per_frame", "flip", "shift_frac",
                              "jitter_m", "occupied_points")
"""The fields the batch functions read (`crjax.train.data`)."""


_check = checker("train.")


def _pos_int(field: str, v: Any) -> None:
    _check(isinstance(v, int) and not isinstance(v, bool) and v >= 1, field,
           "must be a positive integer", v)


def _nonneg(field: str, v: Any) -> None:
    _check(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
           and v >= 0, field, "must be a non-negative finite number", v)


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """One training run.

    task: 'remote' (PIFu model on floor points), 'egocentric' (model on the frame
    itself, one output per next action), 'depth' (the monocular depth network of the
    predicted-depthmap baseline, L1 on log depth) or 'supervised' (the strongly supervised
    encoder-decoder baseline: a dense floorplan of the evaluation square from
    ground truth, `crjax.train.data`). loss: 'classification' (NLL over the 11 step
    classes), 'regression_l1' (smoothed L1 on log(1 + steps)), 'regression_l2' (MSE on
    steps), remote only 'free_space' (BCE on the collision flag), supervised only
    'floorplan' (BCE per grid cell). None (the default) = the task's first loss
    ('classification', or 'floorplan' for supervised).
    model: a `crjax.models.ModelConfig` as a dict. camera: the camera frames are
    rendered with during training (fixes image size, pitch). replay: a
    `crjax.datasets.replay.ReplayConfig` as a dict (label cap, square placement; for the
    supervised task the square its floorplan covers: model.out_size x model.out_size
    cells of `crjax.evaluate.eval_grid`, so out_size is the evaluation grid size).
    steps: optimiser steps. batch_frames: frames per step. points_per_frame: remote
    samples drawn per frame (remote task only).
    lr_init -> lr_peak at warmup_frac of training -> lr_end along a cosine (the paper:
    2e-5, 2e-4 at 30 %, 1e-5). grad_clip: global-norm clip (0 = off).
    flip: random horizontal flips (pixels, points and headings mirrored together;
    supervised: the image and the target's columns).
    shift_frac: std of the random horizontal image shift as a fraction of the width
    (remote / egocentric; the supervised task ignores it: its dense target is tied to
    the camera's pose and cannot move with an image shift).
    jitter_m: std (m) of the Gaussian jitter of remote points on the floor plane.
    checkpoint_every / keep_checkpoints / log_every / eval_every: in steps.
    val_frames: frames of the fixed validation set (val split). seed: data order,
    augmentation and initialisation all derive from it.
    occupied_points: a diagnostic, not the method (remote task only; 0 = off). Each
    remote frame gets this many extra points drawn uniformly on the square; those that
    are truly occupied (privileged ground truth, which collision replay never has) and
    in view are labelled 0 steps at a random heading, the rest are masked out. It tells
    whether the encoder could learn occupancy from the image if it were labelled. Saved
    in `to_dict` only when set, so runs made before the field existed keep their record.
    """

    task: str = "remote"
    loss: str | None = None
    model: dict = dataclasses.field(default_factory=dict)
    camera: CameraConfig | None = None
    replay: dict = dataclasses.field(default_factory=lambda: dict(REMOTE_REPLAY))
    steps: int = 3000
    batch_frames: int = 32
    points_per_frame: int = 32
    lr_init: float = 2e-5
    lr_peak: float = 2e-4
    lr_end: float = 1e-5
    warmup_frac: float = 0.3
    grad_clip: float = 0.0
    flip: bool = True
    shift_frac: float = 0.1
    jitter_m: float = 0.03
    seed: int = 0
    checkpoint_every: int = 250
    keep_checkpoints: int = 2
    log_every: int = 10
    eval_every: int = 500
    val_frames: int = 256
    occupied_points: int = 0

    def __post_init__(self):
        _check(self.task in TASKS, "task", f"unknown task; choose one of {TASKS}", self.task)
        if self.loss is None:
            object.__setattr__(self, "loss", LOSSES[self.task][0])
        _check(self.loss in LOSSES[self.task], "loss",
               f"unknown loss for task {self.task!r}; choose one of {LOSSES[self.task]}",
               self.loss)
        if self.camera is None:
            cam = EGOCENTRIC_CAMERA if self.task == "egocentric" else REMOTE_CAMERA
            object.__setattr__(self, "camera", cam)
        _check(isinstance(self.camera, CameraConfig), "camera", "must be a CameraConfig",
               self.camera)
        for f in ("steps", "batch_frames", "points_per_frame", "checkpoint_every",
                  "keep_checkpoints", "log_every", "eval_every", "val_frames"):
            _pos_int(f, getattr(self, f))
        _check(isinstance(self.seed, int) and not isinstance(self.seed, bool), "seed",
               "must be an integer", self.seed)
        _check(isinstance(self.occupied_points, int) and not isinstance(
            self.occupied_points, bool) and self.occupied_points >= 0, "occupied_points",
            "must be a non-negative integer", self.occupied_points)
        _check(self.occupied_points == 0 or (self.task == "remote" and self.loss
               == "classification"), "occupied_points",
               "is a diagnostic of remote classification only (its label 0 is a class)",
               self.occupied_points)
        for f in ("lr_init", "lr_peak", "lr_end", "grad_clip", "shift_frac", "jitter_m"):
            _nonneg(f, getattr(self, f))
        _check(self.lr_peak > 0, "lr_peak", "must be positive", self.lr_peak)
        _check(isinstance(self.warmup_frac, (int, float)) and 0 <= self.warmup_frac < 1,
               "warmup_frac", "must be in [0, 1)", self.warmup_frac)
        _check(isinstance(self.flip, bool), "flip", "must be true or false", self.flip)
        # build the nested configs once so invalid values fail here, named
        mc = self.model_config()
        self.replay_config()
        size = (self.camera.height, self.camera.width)
        _check(tuple(mc.image_size) == size, "model.image_size",
               f"must equal the camera's (height, width) {size}", mc.image_size)

    # nested configs (the dicts are what is saved; these are the typed views)
    def model_config(self):
        from ..models.config import ModelConfig

        d = dict(self.model)
        d.setdefault("kind", self.task)
        cfg = ModelConfig.from_dict(d)
        _check(cfg.kind == self.task, "model.kind", f"must match task {self.task!r}", cfg.kind)
        return cfg

    def replay_config(self):
        from crjax.datasets.replay import ReplayConfig

        known = {f.name for f in dataclasses.fields(ReplayConfig)}
        unknown = set(self.replay) - known
        _check(not unknown, "replay", f"unknown fields {sorted(unknown)}", dict(self.replay))
        return ReplayConfig(**self.replay)

    @property
    def warmup_steps(self) -> int:
        return int(round(self.warmup_frac * self.steps))

    def key(self) -> str:
        """Canonical JSON of the config: equal configs give equal keys (for caches of
        compiled functions and for comparing runs)."""
        return json.dumps(self.to_dict(), sort_keys=True)

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["model"] = self.model_config().to_dict()
        d["replay"] = dataclasses.asdict(self.replay_config())
        if not d["occupied_points"]:
            del d["occupied_points"]  # the method itself: records as before the field
        return d

    @staticmethod
    def from_dict(d: dict) -> "TrainConfig":
        if not isinstance(d, dict):
            raise ConfigError(f"train: a config must be a JSON object (got {type(d).__name__})")
        d = dict(d)
        d.pop("comment", None)
        d = fields_of(TrainConfig, d, "train")
        if "camera" in d:
            d["camera"] = build(CameraConfig, d["camera"], "train.camera")
        return TrainConfig(**d)

    @staticmethod
    def current_form(d) -> dict | None:
        """The config dict `d` (a run's record, perhaps written by an older crjax) as
        this version writes it (JSON types): fields added since take their defaults,
        which reproduce what runs did before the fields existed; None where `d` is not
        a config this version reads (a field removed or invalid)."""
        try:
            return json.loads(json.dumps(TrainConfig.from_dict(d).to_dict()))
        except (ConfigError, TypeError, ValueError):
            return None

    @staticmethod
    def load(path: str | Path, **overrides) -> "TrainConfig":
        """Read a JSON config file; `overrides` replace top-level fields."""
        p = Path(path)
        try:
            d = json.loads(p.read_text())
        except FileNotFoundError:
            raise ConfigError(f"train: no config file {p}") from None
        except json.JSONDecodeError as e:
            raise ConfigError(f"train: {p} is not valid JSON: {e}") from None
        if not isinstance(d, dict):
            raise ConfigError(f"train: {p} must hold a JSON object")
        d.update({k: v for k, v in overrides.items() if v is not None})
        return TrainConfig.from_dict(d)


def demo_config(steps: int = 900) -> TrainConfig:
    """The short remote classification run of `crjax demo` (under 5 minutes on 2 cores
    in all): the CPU-scale model of experiments/configs/cpu/remote_classification.json
    with fewer steps and a 7.5x higher peak learning rate (1.5e-3: after 1000 steps on
    360 gibson homes its test DF MAE was 0.216 m, 0.785 x predicting 0, against 0.234 m
    at the paper's 2e-4). On the demo's own dataset (200 training homes, 128 test
    frames) 1000 steps gave 0.216 m (0.82 x predicting 0) and 900 steps 0.220 m (0.83 x),
    the whole demo then taking 284 s instead of 309-313 s."""
    return TrainConfig(model={"kind": "remote", "base_width": 16, "fpn_dim": 64,
                              "mlp": [128, 128, 64]},
                       steps=steps, batch_frames=32, points_per_frame=64,
                       lr_init=1.5e-4, lr_peak=1.5e-3, lr_end=1e-5,
                       checkpoint_every=250, eval_every=250, log_every=10, val_frames=128)
