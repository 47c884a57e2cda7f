"""A PyTorch eager copy of crjax's CPU-scale remote model, to time its training step.

Not part of crjax and not among its dependencies: run it with any Python that has torch
(a scratch environment, e.g. `python3 -m venv /tmp/torchenv && /tmp/torchenv/bin/pip
install torch numpy`):

    /tmp/torchenv/bin/python experiments/torch_reference.py [--threads 2] [--steps 30]

The copy has crjax's layers, shapes and parameter count (912,925 for the default
`experiments/configs/cpu/remote_classification.json`): ResNet-18 layout at width 16 with
GroupNorm and the torchvision stem, the summed stride-4 FPN of width 64, bilinear
sampling at 64 floor points per frame (border clamped, half-pixel centres), the
PIFu-style MLP (128, 128, 64) that sees z = [feature, sin/cos heading, depth code] at
every layer, the three heads, the masked softmax cross-entropy and Adam. Tensors are
channels-last. It prints the median step time and frames/s over `--steps` steps after a
warm-up, on random inputs of the training batch's shapes (32 frames of 64 x 64 x 3), as
one JSON line; `crjax.bench.train` measures the same for crjax.
"""
from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

MEAN = (0.485, 0.456, 0.406)
STD = (0.229, 0.224, 0.225)


def groups(c: int) -> int:
    """crjax.models.resnet.num_groups: the largest divisor <= 32 leaving >= 2 channels."""
    return next(g for g in range(min(32, c // 2), 0, -1) if c % g == 0)


def conv(cin: int, cout: int, k: int, stride: int = 1) -> nn.Conv2d:
    """Bias-free, padding k // 2 (the backbone's convolutions)."""
    return nn.Conv2d(cin, cout, k, stride, k // 2, bias=False)


class Block(nn.Module):
    def __init__(self, cin: int, cout: int, stride: int):
        super().__init__()
        self.c1, self.n1 = conv(cin, cout, 3, stride), nn.GroupNorm(groups(cout), cout)
        self.c2, self.n2 = conv(cout, cout, 3), nn.GroupNorm(groups(cout), cout)
        self.down = None
        if stride != 1 or cin != cout:
            self.down = nn.Sequential(conv(cin, cout, 1, stride), nn.GroupNorm(groups(cout), cout))

    def forward(self, x):
        y = self.n2(self.c2(F.relu(self.n1(self.c1(x)))))
        return F.relu(y + (x if self.down is None else self.down(x)))


class Remote(nn.Module):
    def __init__(self, width: int = 16, fpn: int = 64, mlp=(128, 128, 64), classes: int = 11):
        super().__init__()
        self.register_buffer("mean", torch.tensor(MEAN).view(1, 3, 1, 1))
        self.register_buffer("std", torch.tensor(STD).view(1, 3, 1, 1))
        self.stem = conv(3, width, 7, 2)
        self.stem_norm = nn.GroupNorm(groups(width), width)
        widths = [width * 2 ** i for i in range(4)]
        blocks, cin = [], width
        for i, w in enumerate(widths):
            stage = [Block(cin, w, 1 if i == 0 else 2), Block(w, w, 1)]
            blocks.append(nn.Sequential(*stage))
            cin = w
        self.stages = nn.ModuleList(blocks)
        self.lateral = nn.ModuleList(nn.Conv2d(w, fpn, 1) for w in widths)
        self.output = nn.ModuleList(nn.Conv2d(fpn, fpn, 3, 1, 1) for _ in widths)
        zdim = fpn + 2 + 2
        ins = [zdim] + [h + zdim for h in mlp[:-1]]
        self.hidden = nn.ModuleList(nn.Linear(i, o) for i, o in zip(ins, mlp))
        self.classify = nn.Linear(mlp[-1], classes)
        self.regress = nn.Linear(mlp[-1], 1)
        self.free = nn.Linear(mlp[-1], 1)

    def encode(self, image):
        x = (image.permute(0, 3, 1, 2).float() / 255.0 - self.mean) / self.std
        x = x.contiguous(memory_format=torch.channels_last)
        x = F.max_pool2d(F.relu(self.stem_norm(self.stem(x))), 3, 2, 1)
        feats = []
        for stage in self.stages:
            x = stage(x)
            feats.append(x)
        lat = [m(f) for m, f in zip(self.lateral, feats)]
        tops = [lat[-1]]
        for i in range(len(lat) - 2, -1, -1):
            tops.append(lat[i] + F.interpolate(tops[-1], size=lat[i].shape[2:], mode="nearest"))
        outs = [m(p) for m, p in zip(self.output, tops[::-1])]
        merged = outs[0]
        for o in outs[1:]:
            merged = merged + F.interpolate(o, size=outs[0].shape[2:], mode="bilinear",
                                            align_corners=False)
        return F.relu(merged)

    def forward(self, image, pixel, heading, depth):
        feats = self.encode(image)
        H, W = image.shape[1:3]
        grid = torch.stack([pixel[..., 0] / W * 2 - 1, pixel[..., 1] / H * 2 - 1], -1)
        phi = F.grid_sample(feats, grid[:, :, None], mode="bilinear", padding_mode="border",
                            align_corners=False)[..., 0].transpose(1, 2)   # (B, P, C)
        z = torch.cat([phi, torch.sin(heading)[..., None], torch.cos(heading)[..., None],
                       depth[..., None] / 4, torch.log(depth.clamp(min=0.1))[..., None]], -1)
        h = z
        for i, layer in enumerate(self.hidden):
            h = F.relu(layer(z if i == 0 else torch.cat([h, z], -1)))
        return self.classify(h), self.regress(h)[..., 0], self.free(h)[..., 0]


def masked_nll(logits, label, mask):
    nll = F.cross_entropy(logits.reshape(-1, logits.shape[-1]), label.reshape(-1),
                          reduction="none")
    m = mask.reshape(-1)
    return (nll * m).sum() / m.sum().clamp(min=1.0)


def batch(frames: int, points: int, size: int, g: torch.Generator) -> tuple:
    image = torch.randint(0, 256, (frames, size, size, 3), dtype=torch.uint8, generator=g)
    pixel = torch.rand(frames, points, 2, generator=g) * size
    heading = (torch.rand(frames, points, generator=g) * 2 - 1) * np.pi
    depth = torch.rand(frames, points, generator=g) * 4 + 0.2
    label = torch.randint(0, 11, (frames, points), generator=g)
    mask = (torch.rand(frames, points, generator=g) < 0.8).float()
    return image, pixel, heading, depth, label, mask


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--steps", type=int, default=30)
    ap.add_argument("--warmup", type=int, default=5)
    ap.add_argument("--frames", type=int, default=32)
    ap.add_argument("--points", type=int, default=64)
    ap.add_argument("--size", type=int, default=64)
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    model = Remote().to(memory_format=torch.channels_last)
    n = sum(p.numel() for p in model.parameters())
    opt = torch.optim.Adam(model.parameters(), lr=2e-4)
    g = torch.Generator().manual_seed(0)
    batches = [batch(args.frames, args.points, args.size, g) for _ in range(4)]
    times = []
    for s in range(args.warmup + args.steps):
        image, pixel, heading, depth, label, mask = batches[s % len(batches)]
        t = time.perf_counter()
        logits, _, _ = model(image, pixel, heading, depth)
        loss = masked_nll(logits, label, mask)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        times.append(time.perf_counter() - t)
    step = float(np.median(times[args.warmup:]))
    print(json.dumps({"torch": torch.__version__, "threads": args.threads, "params": n,
                      "batch": args.frames, "step_ms": 1e3 * step,
                      "frames_per_s": args.frames / step}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
