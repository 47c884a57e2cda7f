"""Write every training config into the package, src/crjax/data/configs/ (experiments/configs
links to it), run: python experiments/make_configs.py.

cpu/   reduced scale: finishes on a 2-core CPU (the `make train` default is
       cpu/remote_classification.json, about 20 minutes).
paper/ the paper's scale for GPUs: ResNet-18 at width 64, FPN 256, 256 x 256 frames,
       20 epochs over the 360 x 10 x 500 training frames (remote; egocentric 5 epochs).
Every file is a `crjax.train.TrainConfig` as JSON; `crjax train --config FILE` runs it.
"""
import json
from pathlib import Path

HERE = Path(__file__).resolve().parents[1] / "src" / "crjax" / "data" / "configs"
FRAMES = 360 * 10 * 500  # the paper's training frames

REMOTE_LOSSES = ("classification", "regression_l1", "regression_l2")
EGO_LOSSES = ("classification", "regression_l1", "regression_l2")


def remote(loss, angle, scale):
    cpu = scale == "cpu"
    model = {"kind": "remote", "use_angle": angle,
             "base_width": 16 if cpu else 64, "fpn_dim": 64 if cpu else 256,
             "mlp": [128, 128, 64] if cpu else [512, 256, 128],
             "image_size": [64, 64] if cpu else [256, 256]}
    size = 64 if cpu else 256
    batch = 32 if cpu else 64
    steps = 3000 if cpu else 20 * FRAMES // batch
    return {"comment": f"remote {loss}, {'with' if angle else 'without'} angle, {scale} scale",
            "task": "remote", "loss": loss, "model": model,
            "camera": {"width": size, "height": size, "hfov_deg": 90.0, "height_m": 1.5,
                       "pitch_deg": 0.0},
            "replay": {"cap": 10, "square_near": 1.5, "square_size": 4.0},
            "steps": steps, "batch_frames": batch, "points_per_frame": 64 if cpu else 128,
            "checkpoint_every": 250 if cpu else 5000, "eval_every": 500 if cpu else 20000,
            "log_every": 10 if cpu else 100, "val_frames": 256 if cpu else 2048}


SENSES = {"rgb": "32 x 32 RGB", "echo": "binaural echo spectrogram",
          "fused": "binaural echoes and 32 x 32 RGB"}


def egocentric(loss, scale, sensor="rgb"):
    cpu = scale == "cpu"
    batch = 64 if cpu else 256
    steps = 3000 if cpu else 5 * FRAMES // batch
    model = {"kind": "egocentric", "base_width": 16 if cpu else 64}
    if sensor != "rgb":
        model["sensor"] = sensor
    return {"comment": f"egocentric {loss}, {scale} scale ({SENSES[sensor]}, use a 45-degree "
                       f"turn dataset: crjax data --egocentric)",
            "task": "egocentric", "loss": loss,
            "model": model,
            "camera": {"width": 32, "height": 32, "hfov_deg": 90.0, "height_m": 1.5,
                       "pitch_deg": 0.0},
            "steps": steps, "batch_frames": batch, "checkpoint_every": 500 if cpu else 5000,
            "eval_every": 1000 if cpu else 5000, "log_every": 10 if cpu else 100,
            "val_frames": 1024 if cpu else 8192}


def supervised(scale):
    """The strongly supervised encoder-decoder baseline (Table 1 "Supervised"): the
    remote configs' backbone, camera, square and schedule; the image vector (paper:
    2048-D) decoded into a 64 x 64 floorplan of the 4 m x 4 m square (the evaluation
    grid). No image shift (its dense target cannot follow a shifted image); flips
    mirror image and target."""
    base = remote("classification", False, scale)
    cpu = scale == "cpu"
    model = {"kind": "supervised", "base_width": base["model"]["base_width"],
             "image_size": base["model"]["image_size"],
             "embed_dim": 256 if cpu else 2048, "out_size": 64,
             "decoder_channels": 32 if cpu else 128}
    keep = ("camera", "replay", "steps", "batch_frames", "checkpoint_every", "eval_every",
            "log_every", "val_frames")
    return {"comment": f"supervised encoder-decoder floorplan baseline (dense ground truth, "
                       f"BCE), {scale} scale",
            "task": "supervised", "loss": "floorplan", "model": model,
            **{k: base[k] for k in keep}, "shift_frac": 0.0}


def depth(scale):
    """The monocular depth network of the predicted-depthmap baseline (Table 1
    "Predicted depthmap"): the remote configs' backbone, FPN, camera and schedule, L1 on
    log depth against the renderer's depth of the training frames."""
    base = remote("classification", False, scale)
    model = {"kind": "depth", "base_width": base["model"]["base_width"],
             "fpn_dim": base["model"]["fpn_dim"], "image_size": base["model"]["image_size"]}
    keep = ("camera", "replay", "steps", "batch_frames", "checkpoint_every", "eval_every",
            "log_every", "val_frames")
    return {"comment": f"monocular depth network of the predicted-depthmap baseline, "
                       f"{scale} scale", "task": "depth", "loss": "depth_l1", "model": model,
            **{k: base[k] for k in keep}}


def main():
    for scale in ("cpu", "paper"):
        out = HERE / scale
        out.mkdir(exist_ok=True)
        files = {}
        for loss in REMOTE_LOSSES:
            files[f"remote_{loss}.json"] = remote(loss, True, scale)
            files[f"remote_{loss}_noangle.json"] = remote(loss, False, scale)
        files["remote_free_space.json"] = remote("free_space", False, scale)
        for loss in EGO_LOSSES:
            files[f"egocentric_{loss}.json"] = egocentric(loss, scale)
        for sensor in ("echo", "fused"):
            for loss in ("classification", "regression_l1"):
                files[f"egocentric_{sensor}_{loss}.json"] = egocentric(loss, scale, sensor)
        files["supervised.json"] = supervised(scale)
        files["depth_prediction.json"] = depth(scale)
        for name, cfg in files.items():
            (out / name).write_text(json.dumps(cfg, indent=1) + "\n")
        print(f"{out}: {len(files)} configs")


if __name__ == "__main__":
    main()
