"""Training-time augmentation, every draw from one seeded ``numpy.random.Generator``.

Geometric: horizontal and vertical flips, each moving the box and fixing the yaw (the finger axis
direction (cos ψ, sin ψ) in image u, v: an h-flip negates u, so ψ → π − ψ; a v-flip negates v, so
ψ → −ψ; both wrapped to (−π/2, π/2]). Photometric (``colour``): hue rotation, saturation scaling,
grayscale, brightness/contrast, Gaussian blur, on the colour image only — depth is geometry.
``photometric="none"`` switches it off, because which of the two transfers across knob
appearances is something to measure, not to assume.

Measured (fast config, 250 iterations, synthetic squares whose yaw shows only as a bar inside
them): without photometric jitter, or with brightness/contrast/blur alone, the held-out median yaw
error was 1.3–1.4°; with the hue/saturation/grayscale part the yaw head had learnt nothing (49°,
chance) after 250 or 480 iterations, while detection was unaffected (recall 100 %). Hence ``none``
is the training default and ``colour`` an experiment to run explicitly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from .dataset import wrap_yaw

PHOTOMETRIC = ("none", "colour")


@dataclass
class Sample:
    rgb: np.ndarray  # H×W×3 uint8
    depth: np.ndarray  # H×W float32 m
    box: tuple[float, float, float, float] | None  # x1, y1, x2, y2 px; None for a negative
    yaw: float | None  # rad, (−π/2, π/2]


def hflip(s: Sample) -> Sample:
    w = s.rgb.shape[1]
    box = None if s.box is None else (w - s.box[2], s.box[1], w - s.box[0], s.box[3])
    yaw = None if s.yaw is None else wrap_yaw(math.pi - s.yaw)
    return Sample(s.rgb[:, ::-1], s.depth[:, ::-1], box, yaw)


def vflip(s: Sample) -> Sample:
    h = s.rgb.shape[0]
    box = None if s.box is None else (s.box[0], h - s.box[3], s.box[2], h - s.box[1])
    yaw = None if s.yaw is None else wrap_yaw(-s.yaw)
    return Sample(s.rgb[::-1], s.depth[::-1], box, yaw)


def colour_jitter(rgb: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Hue rotation, saturation, grayscale, brightness/contrast and blur, each by chance: the
    knobs and handles come in colours and lights the training scenes may not have."""
    out = np.ascontiguousarray(rgb)
    hue, sat = rng.random() < 0.5, rng.random() < 0.5
    if hue or sat:
        hsv = cv2.cvtColor(out, cv2.COLOR_RGB2HSV)  # H in [0, 180)
        if hue:
            hsv[..., 0] = ((hsv[..., 0].astype(np.int16) + int(rng.integers(0, 180))) % 180).astype(np.uint8)
        if sat:
            hsv[..., 1] = np.clip(hsv[..., 1].astype(np.float32) * rng.uniform(0.4, 1.6), 0, 255).astype(np.uint8)
        out = cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)
    if rng.random() < 0.1:
        out = cv2.cvtColor(cv2.cvtColor(out, cv2.COLOR_RGB2GRAY), cv2.COLOR_GRAY2RGB)
    if rng.random() < 0.8:
        contrast, brightness = rng.uniform(0.7, 1.3), rng.uniform(-40.0, 40.0)
        f = out.astype(np.float32)
        mean = float(f.mean())
        out = np.clip((f - mean) * contrast + mean + brightness, 0, 255).astype(np.uint8)
    if rng.random() < 0.2:
        out = cv2.GaussianBlur(out, (0, 0), sigmaX=rng.uniform(0.4, 1.2))
    return out


def augment(s: Sample, rng: np.random.Generator, photometric: str = "none", flips: bool = True) -> Sample:
    """A randomly flipped (p = 0.5 each way) and, for ``colour``, photometrically jittered copy;
    arrays come back contiguous (torch needs positive strides)."""
    if photometric not in PHOTOMETRIC:
        raise ValueError(f"unknown photometric augmentation '{photometric}' (expected one of {', '.join(PHOTOMETRIC)})")
    if flips and rng.random() < 0.5:
        s = hflip(s)
    if flips and rng.random() < 0.5:
        s = vflip(s)
    rgb = colour_jitter(s.rgb, rng) if photometric == "colour" else s.rgb
    return Sample(np.ascontiguousarray(rgb), np.ascontiguousarray(s.depth), s.box, s.yaw)


__all__ = ["PHOTOMETRIC", "Sample", "augment", "colour_jitter", "hflip", "vflip"]
