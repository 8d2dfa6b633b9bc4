"""What the detector costs on this machine: training images/s (batch 8, one optimiser step per
batch) and inference ms per 320×240 frame, for both configurations, measured in one run on frames
of a dataset (``ec bench vision`` calls this; ``python -m ec_perception.detector bench``)."""

from __future__ import annotations

import os
import time
from typing import Any

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import torch  # noqa: E402

from .dataset import load_dataset  # noqa: E402
from .model import build_model, to_input  # noqa: E402

CONFIGS = ("fast", "r50fpn")


def _batch(dataset, start: int, size: int, input: str) -> tuple[list[torch.Tensor], list[dict[str, torch.Tensor]]]:
    images, targets = [], []
    frames = dataset.frames
    for i in range(size):
        f = frames[(start + i) % len(frames)]
        images.append(to_input(f.rgb, f.depth, input))
        box = f.box if f.visible else None
        if box is None:
            targets.append({"boxes": torch.zeros((0, 4)), "labels": torch.zeros((0,), dtype=torch.int64), "yaw": torch.zeros((0,))})
        else:
            targets.append({"boxes": torch.tensor([box], dtype=torch.float32), "labels": torch.ones((1,), dtype=torch.int64), "yaw": torch.tensor([f.yaw], dtype=torch.float32)})
    return images, targets


def measure(dataset_path: str, steps: int = 3, frames: int = 10, batch: int = 8, input: str = "rgb") -> dict[str, Any]:
    torch.set_num_threads(2)
    torch.manual_seed(0)
    dataset = load_dataset(dataset_path)
    out: dict[str, Any] = {"batch": batch, "threads": torch.get_num_threads(), "image_size": [dataset.height, dataset.width]}
    for config in CONFIGS:
        model = build_model(config, input)
        optimiser = torch.optim.AdamW(model.parameters(), lr=1e-4)
        model.train()
        images, targets = _batch(dataset, 0, batch, input)
        sum(model(images, targets).values()).backward()  # warm-up
        optimiser.step()
        start = time.perf_counter()
        for s in range(steps):
            images, targets = _batch(dataset, (s + 1) * batch, batch, input)
            optimiser.zero_grad()
            sum(model(images, targets).values()).backward()
            optimiser.step()
        step_s = (time.perf_counter() - start) / steps
        model.eval()
        times = []
        with torch.inference_mode():
            x = to_input(dataset.frames[0].rgb, dataset.frames[0].depth, input)
            model([x])  # warm-up
            for i in range(frames):
                f = dataset.frames[i % len(dataset.frames)]
                x = to_input(f.rgb, f.depth, input)
                t = time.perf_counter()
                model([x])
                times.append(time.perf_counter() - t)
        times.sort()
        out[config] = {
            "train_s_per_step": step_s,
            "train_images_per_s": batch / step_s,
            "inference_ms_median": 1000.0 * times[len(times) // 2],
            "inference_ms_mean": 1000.0 * sum(times) / len(times),
        }
    return out
