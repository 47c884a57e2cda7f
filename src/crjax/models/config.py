"""`ModelConfig`: the frozen description of one network, saved beside its checkpoints.

Three kinds of network share one config type:

- ``"remote"``: the paper's main model (Sec. 3.3, "Predicting Remote Locations"): a
  ResNet-18 encoder with an FPN and a PIFu-style pixel-aligned decoder that predicts, for a
  floor point seen at an image pixel, the distribution over steps to the next collision
  (classes 0..9 and 10 = "10 or more") conditioned on the heading alpha and the point's
  projected depth (`crjax.models.pifu.RemoteModel`).
- ``"egocentric"``: the current-location model on 32 x 32 RGB, one output per next action
  (`crjax.models.egocentric.EgocentricModel`).
- ``"supervised"``: the strongly supervised encoder-decoder baseline that predicts a dense
  floorplan of the 4 m x 4 m square in front of the agent
  (`crjax.models.supervised.SupervisedModel`).
- ``"depth"``: the monocular depth network of the predicted-depthmap baseline, on the
  remote model's ResNet + FPN (`crjax.models.depth.DepthModel`).

Settings left as ``None`` are resolved per kind in ``__post_init__`` (so a saved config
is always explicit): ``stage_sizes`` (2,2,2,2) = ResNet-18 for remote/supervised and
(2,2,2) = ResNet-14 for egocentric; ``stem`` "imagenet" / "small"; ``image_size``
(64, 64) (the renderer's default camera) / (32, 32).
"""
from __future__ import annotations

import dataclasses
import json
from typing import Any

from crjax.checks import checker, fields_of

KINDS = ("remote", "egocentric", "supervised", "depth")
NORMS = ("group", "batch")
STEMS = ("imagenet", "small")
SENSORS = ("rgb", "echo", "fused")

_DEFAULT_STAGES = {"remote": (2, 2, 2, 2), "supervised": (2, 2, 2, 2), "egocentric": (2, 2, 2),
                   "depth": (2, 2, 2, 2)}
_DEFAULT_STEM = {"remote": "imagenet", "supervised": "imagenet", "egocentric": "small",
                 "depth": "imagenet"}
_DEFAULT_IMAGE = {"remote": (64, 64), "supervised": (64, 64), "egocentric": (32, 32),
                  "depth": (64, 64)}


_check = checker("model.")


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _int_tuple(field: str, value: Any, min_len: int, min_value: int) -> tuple[int, ...]:
    ok = isinstance(value, (tuple, list)) and len(value) >= min_len and all(
        _is_int(v) and v >= min_value for v in value)
    _check(ok, field, f"must be a sequence of at least {min_len} integers >= {min_value}",
           value)
    return tuple(int(v) for v in value)


@dataclasses.dataclass(frozen=True)
class ModelConfig:
    """One network's architecture (no training settings).

    kind: "remote" | "egocentric" | "supervised" (see the module docstring).
    stage_sizes: BasicBlocks per ResNet stage; stage i has base_width * 2**i channels and
        stride 1 (first stage) or 2. None -> (2,2,2,2) (ResNet-18) for remote/supervised,
        (2,2,2) (ResNet-14: 1 stem conv + 12 block convs + 1 linear layer) for egocentric.
    base_width: channels of the stem and the first stage (64 = the paper's ResNet-18;
        CPU-sized configs use 8..32).
    norm: "group" (GroupNorm, independent of the batch, the default) or "batch"
        (BatchNorm; needs ``mutable=["batch_stats"]`` when training).
    stem: "imagenet" (torchvision: 7x7 stride-2 conv + 3x3 stride-2 max pool) or "small"
        (3x3 stride-1 conv, no pool; for 32 x 32 inputs). None -> per kind.
    fpn_dim: channels of the FPN levels and of the remote model's stride-4 feature map.
    mlp: hidden widths of the remote model's point decoder (PIFu style: the point's input
        vector is concatenated to every hidden layer's input).
    use_angle: condition the remote decoder on the heading alpha (False: the angle
        encoding is all zeros, so outputs do not depend on the heading; the parameter
        shapes are identical either way).
    use_depth: condition the remote decoder on the point's projected depth (same rule).
    angle_harmonics: the heading is encoded as sin(k alpha), cos(k alpha), k = 1..n.
    num_classes: steps-to-collision classes; 11 = steps 0..9 and "10 or more".
    image_size: (H, W) in pixels the model is built for; H and W must be multiples of the
        encoder's total stride (32 for the ResNet-18 with the imagenet stem). Used by
        `init_params` when no image shape is given. None -> per kind.
    embed_dim: the supervised baseline's image vector (paper: 2048).
    out_size: the supervised baseline's floorplan is out_size x out_size cells covering
        the 4 m x 4 m evaluation square (final paper: 64); a multiple of 8, i.e. 4 * 2**n
        with n >= 1 upsampling stages from a 4 x 4 seed.
    decoder_channels: channels of the supervised decoder's first upsampling stage
        (halved at each later stage, at least 8).
    sensor: what an egocentric model perceives: "rgb" (the frame), "echo" (the binaural
        spectrogram of `crjax.echo.features`) or "fused" (both); other kinds take "rgb".
    """

    kind: str = "remote"
    stage_sizes: tuple[int, ...] | None = None
    base_width: int = 64
    norm: str = "group"
    stem: str | None = None
    fpn_dim: int = 256
    mlp: tuple[int, ...] = (512, 256, 128)
    use_angle: bool = True
    use_depth: bool = True
    angle_harmonics: int = 1
    num_classes: int = 11
    image_size: tuple[int, int] | None = None
    embed_dim: int = 2048
    out_size: int = 64
    decoder_channels: int = 128
    sensor: str = "rgb"

    def __post_init__(self):
        _check(self.kind in KINDS, "kind", f"must be one of {KINDS}", self.kind)
        resolve = {"stage_sizes": _DEFAULT_STAGES, "stem": _DEFAULT_STEM,
                   "image_size": _DEFAULT_IMAGE}
        for f, table in resolve.items():
            if getattr(self, f) is None:
                object.__setattr__(self, f, table[self.kind])
        object.__setattr__(self, "stage_sizes",
                           _int_tuple("stage_sizes", self.stage_sizes, 1, 1))
        _check(_is_int(self.base_width) and self.base_width >= 2, "base_width",
               "must be an integer >= 2", self.base_width)
        _check(self.norm in NORMS, "norm", f"must be one of {NORMS}", self.norm)
        _check(self.stem in STEMS, "stem", f"must be one of {STEMS}", self.stem)
        _check(_is_int(self.fpn_dim) and self.fpn_dim >= 1, "fpn_dim",
               "must be a positive integer", self.fpn_dim)
        object.__setattr__(self, "mlp", _int_tuple("mlp", self.mlp, 1, 1))
        for f in ("use_angle", "use_depth"):
            _check(isinstance(getattr(self, f), bool), f, "must be a bool", getattr(self, f))
        _check(_is_int(self.angle_harmonics) and 1 <= self.angle_harmonics <= 16,
               "angle_harmonics", "must be an integer in [1, 16]", self.angle_harmonics)
        _check(_is_int(self.num_classes) and self.num_classes >= 2, "num_classes",
               "must be an integer >= 2", self.num_classes)
        size = _int_tuple("image_size", self.image_size, 2, 1)
        _check(len(size) == 2, "image_size", "must be (H, W)", self.image_size)
        s = self.total_stride
        _check(all(v % s == 0 and v >= s for v in size), "image_size",
               f"H and W must be positive multiples of the encoder's total stride {s}", size)
        object.__setattr__(self, "image_size", size)
        _check(_is_int(self.embed_dim) and self.embed_dim >= 1, "embed_dim",
               "must be a positive integer", self.embed_dim)
        _check(_is_int(self.out_size) and self.out_size >= 8 and _is_pow2(self.out_size // 4)
               and self.out_size % 4 == 0, "out_size",
               "must be 4 * 2**n with n >= 1 (8, 16, 32, 64, ...)", self.out_size)
        _check(_is_int(self.decoder_channels) and self.decoder_channels >= 1,
               "decoder_channels", "must be a positive integer", self.decoder_channels)
        _check(self.sensor in SENSORS, "sensor", f"must be one of {SENSORS}", self.sensor)
        _check(self.sensor == "rgb" or self.kind == "egocentric", "sensor",
               "only an egocentric model hears echoes ('rgb' for this kind)", self.sensor)

    @property
    def total_stride(self) -> int:
        """Stride (image pixels per cell) of the encoder's last feature map."""
        return (4 if self.stem == "imagenet" else 1) * 2 ** (len(self.stage_sizes) - 1)

    @property
    def angle_dim(self) -> int:
        """Length of the heading encoding fed to the remote decoder."""
        return 2 * self.angle_harmonics

    def to_dict(self) -> dict:
        """A JSON-serialisable dict (tuples become lists); `from_dict` inverts it."""
        d = dataclasses.asdict(self)
        return json.loads(json.dumps(d))

    @staticmethod
    def from_dict(d: dict) -> "ModelConfig":
        d = fields_of(ModelConfig, d, "model")
        for f in ("stage_sizes", "mlp", "image_size"):
            if isinstance(d.get(f), list):
                d[f] = tuple(d[f])
        return ModelConfig(**d)


def _is_pow2(n: int) -> bool:
    return n >= 1 and n & (n - 1) == 0
