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

``scene`` adds to ``colour`` what a new mechanism and a cluttered table bring: RGB channel
shuffles and colour dropout (the model must not need the demonstrated knob's colour), pasted
flat distractor-like blobs of random colours, random erasing outside the box, a blended random
background outside a margin around the box, and depth noise and dropout. The robot stays in the demonstration's own scene, as a real one would: all of it is
image-level.

``knob`` adds to ``colour`` a new colour for the part in the box: the pixels nearest the camera
inside the box (within 1.5 cm of the nearest depth there: the knob's top, not the housing under
it) are repainted with a random colour — dark ones included — keeping their shading, and half the
time the part around it (what rises above the table in a window four boxes wide) gets another.
Lock 1's knob is red on grey; lock 3's is black on brass, which no hue, saturation or brightness
change of red on grey reaches.

``surface`` repaints whole parts, found by their relief (``relief.py``), not the box's pixels:
a bar is longer than the gripper-width label square, and ``knob`` painted a square of it (a
patch that no real bar has). Half the time, every raised region that the box holds some of gets
a random colour (dark ones included), and then half the time the plane it stands on does too,
over the whole image (fitted to the flat ring around the part, depth within 5 mm of it): a
drawer's front, or a lock's housing or table. Drawer 1's silver bar on oak and drawer 2's gold
bar on grey swap which of the two is the lighter. And 30 % of the samples lose their colour image
altogether (mid-grey; ``COLOUR_DROPOUT``): the colour path alone found drawer 2's bar in none of
its views, so the model must also learn to find the part from depth and relief.

In-plane rotation (``rotate``): turning colour and depth about the principal point is a roll of the
camera about its optical axis, exact for any tilt when fx = fy (the wrist camera's): the finger
axis in the camera frame turns by the same angle, ψ → ψ + θ, and the label square's projected
corners turn with the image, so the box is re-derived from them. A box whose corner leaves the
image becomes a negative, as the labels define. Every yaw then appears at every camera distance,
whatever the funnel's path.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from ..half_turn import wrap_half_turn
from .relief import relief

PHOTOMETRIC = ("none", "colour", "knob", "surface", "scene")
#: ``surface``: the share of samples whose colour image is blanked (mid-grey), so that the
#: model also learns to find the part from depth and relief alone.
COLOUR_DROPOUT = 0.3


@dataclass
class Sample:
    rgb: np.ndarray  # H×W×3 uint8
    depth: np.ndarray  # H×W float32 m
    box: tuple[float, float, float, float] | None  # x1, y1, x2, y2 px; None for a negative
    yaw: float | None  # rad, (−π/2, π/2]
    corners: np.ndarray | None = None  # 4×2 px: the label square's projected corners (unclipped)


def hflip(s: Sample) -> Sample:
    w = s.rgb.shape[1]
    box = None if s.box is None else (w - s.box[2], s.box[1], w - s.box[0], s.box[3])
    yaw = None if s.yaw is None else wrap_half_turn(math.pi - s.yaw)
    corners = None if s.corners is None else np.stack([w - s.corners[:, 0], s.corners[:, 1]], axis=1)
    return Sample(s.rgb[:, ::-1], s.depth[:, ::-1], box, yaw, corners)


def vflip(s: Sample) -> Sample:
    h = s.rgb.shape[0]
    box = None if s.box is None else (s.box[0], h - s.box[3], s.box[2], h - s.box[1])
    yaw = None if s.yaw is None else wrap_half_turn(-s.yaw)
    corners = None if s.corners is None else np.stack([s.corners[:, 0], h - s.corners[:, 1]], axis=1)
    return Sample(s.rgb[::-1], s.depth[::-1], box, yaw, corners)


def rotate(s: Sample, angle: float, principal: tuple[float, float]) -> Sample:
    """The camera rolled about its optical axis so that the image turns by ``angle`` (rad, image
    u toward v) about ``principal``: exact for a pinhole with fx = fy (module docs)."""
    h, w = s.depth.shape
    m = cv2.getRotationMatrix2D(principal, -math.degrees(angle), 1.0)
    rgb = cv2.warpAffine(np.ascontiguousarray(s.rgb), m, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=(0, 0, 0))
    depth = cv2.warpAffine(np.ascontiguousarray(s.depth), m, (w, h), flags=cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=0.0)
    if s.box is None:
        return Sample(rgb, depth, None, None, None)
    corners = s.corners if s.corners is not None else np.array([[s.box[0], s.box[1]], [s.box[2], s.box[1]], [s.box[2], s.box[3]], [s.box[0], s.box[3]]], float)
    turned = corners @ m[:, :2].T + m[:, 2]
    inside = (turned[:, 0] >= 0).all() and (turned[:, 1] >= 0).all() and (turned[:, 0] <= w).all() and (turned[:, 1] <= h).all()
    if not inside:
        return Sample(rgb, depth, None, None, None)
    box = (float(turned[:, 0].min()), float(turned[:, 1].min()), float(turned[:, 0].max()), float(turned[:, 1].max()))
    yaw = None if s.yaw is None else wrap_half_turn(s.yaw + angle)
    return Sample(rgb, depth, box, yaw, turned)


def recolour_part(s: Sample, rng: np.random.Generator) -> Sample:
    """The ``knob`` part (module docs): the nearest surface in the box repainted, shading kept."""
    if s.box is None:
        return s
    h, w = s.depth.shape
    x1, y1 = int(max(0, math.floor(s.box[0]))), int(max(0, math.floor(s.box[1])))
    x2, y2 = int(min(w, math.ceil(s.box[2]))), int(min(h, math.ceil(s.box[3])))
    d = s.depth[y1:y2, x1:x2]
    valid = d > 0
    if x2 <= x1 or y2 <= y1 or not valid.any():
        return s
    near = float(np.percentile(d[valid], 5))
    mask = valid & (d < near + 0.015)
    rgb = np.array(s.rgb, dtype=np.uint8, copy=True)
    patch = rgb[y1:y2, x1:x2].astype(np.float32)
    grey = patch.mean(axis=2)
    shade = grey[mask] / max(float(grey[mask].mean()), 1.0)
    colour = rng.uniform(0, 40, 3) if rng.random() < 0.3 else rng.uniform(0, 255, 3)
    patch[mask] = np.clip(shade[:, None] * colour[None, :], 0, 255)
    rgb[y1:y2, x1:x2] = patch.astype(np.uint8)
    if rng.random() < 0.5:
        # The part under it (housing, plate): what rises above the table in a window 4 boxes
        # wide, the knob excluded, gets a colour of its own.
        bw, bh = x2 - x1, y2 - y1
        wx1, wy1, wx2, wy2 = max(0, x1 - 2 * bw), max(0, y1 - 2 * bh), min(w, x2 + 2 * bw), min(h, y2 + 2 * bh)
        dw = s.depth[wy1:wy2, wx1:wx2]
        if (dw > 0).sum() > 10:
            # The table as a plane in the image (depth is affine in u, v for a plane): fitted,
            # then refitted on what lies at or beyond it.
            vv, uu = np.nonzero(dw > 0)
            z = dw[vv, uu].astype(np.float64)
            a = np.stack([uu, vv, np.ones_like(uu)], axis=1).astype(np.float64)
            keep = np.ones(len(z), bool)
            for _ in range(3):
                coef = np.linalg.lstsq(a[keep], z[keep], rcond=None)[0]
                keep = z - a @ coef > -0.004
            table = np.zeros_like(dw, dtype=np.float64)
            table[vv, uu] = a @ coef
            part = (dw > 0) & (dw < table - 0.008)
            part[y1 - wy1 : y2 - wy1, x1 - wx1 : x2 - wx1] &= ~mask
            region = rgb[wy1:wy2, wx1:wx2].astype(np.float32)
            g = region.mean(axis=2)
            if part.any():
                tone = g[part] / max(float(g[part].mean()), 1.0)
                region[part] = np.clip(tone[:, None] * rng.uniform(20, 255, 3)[None, :], 0, 255)
                rgb[wy1:wy2, wx1:wx2] = region.astype(np.uint8)
    return Sample(rgb, s.depth, s.box, s.yaw, s.corners)


def _repaint(rgb: np.ndarray, mask: np.ndarray, colour: np.ndarray) -> None:
    """``mask``'s pixels in ``colour``, their shading (grey level over the mask's mean) kept."""
    f = rgb[mask].astype(np.float32)
    tone = f.mean(axis=1) / max(float(f.mean()), 1.0)
    rgb[mask] = np.clip(tone[:, None] * colour[None, :], 0, 255).astype(np.uint8)


def recolour_surface(s: Sample, rng: np.random.Generator) -> Sample:
    """The ``surface`` part (module docs): the raised part through the box and, by chance, the
    plane it stands on, each repainted over the whole image, shading kept."""
    if s.box is None:
        return s
    h, w = s.depth.shape
    x1, y1 = int(max(0, math.floor(s.box[0]))), int(max(0, math.floor(s.box[1])))
    x2, y2 = int(min(w, math.ceil(s.box[2]))), int(min(h, math.ceil(s.box[3])))
    if x2 <= x1 or y2 <= y1:
        return s
    r = relief(s.depth)
    # The part: every raised (≥ 1 cm) region that the box holds some of: the whole bar, not
    # the square of it that the label's box covers.
    count, labels = cv2.connectedComponents((r > 0.2).astype(np.uint8), connectivity=8)
    inside = np.unique(labels[y1:y2, x1:x2])
    part = np.isin(labels, inside[inside > 0])
    if not part.any():
        return s
    rgb = np.array(s.rgb, dtype=np.uint8, copy=True)
    _repaint(rgb, part, rng.uniform(0, 40, 3) if rng.random() < 0.3 else rng.uniform(0, 255, 3))
    if rng.random() < 0.5:
        # The surface under it: flat cells in a ring around the part, fitted as a plane (depth is
        # affine in u, v for a plane) and extended to every pixel within 5 mm of it.
        ring = cv2.dilate(part.astype(np.uint8), np.ones((15, 15), np.uint8)).astype(bool) & ~part & (r < 0.05) & (s.depth > 0)
        if ring.sum() >= 20:
            vv, uu = np.nonzero(ring)
            a = np.stack([uu, vv, np.ones_like(uu)], axis=1).astype(np.float64)
            coef = np.linalg.lstsq(a, s.depth[vv, uu].astype(np.float64), rcond=None)[0]
            gv, gu = np.mgrid[0:h, 0:w]
            on = (s.depth > 0) & ~part & (np.abs(s.depth - (coef[0] * gu + coef[1] * gv + coef[2])) < 0.005)
            if on.any():
                _repaint(rgb, on, rng.uniform(20, 255, 3))
    return Sample(rgb, s.depth, s.box, s.yaw, s.corners)


def scene_jitter(s: Sample, rng: np.random.Generator) -> Sample:
    """The ``scene`` part (module docs): channels, pasted blobs, erasing, background, depth noise."""
    rgb = np.array(s.rgb, dtype=np.uint8, copy=True)
    depth = np.array(s.depth, dtype=np.float32, copy=True)
    h, w = depth.shape
    if rng.random() < 0.3:
        rgb = rgb[..., rng.permutation(3)]
    if rng.random() < 0.15:
        rgb[:] = rgb.mean(axis=2, keepdims=True).astype(np.uint8)
    box = s.box
    keep = np.zeros((h, w), bool)
    if box is not None:
        bw, bh = box[2] - box[0], box[3] - box[1]
        x0, y0 = int(max(0, box[0] - bw)), int(max(0, box[1] - bh))
        x1, y1 = int(min(w, box[2] + bw + 1)), int(min(h, box[3] + bh + 1))
        keep[y0:y1, x0:x1] = True
    # Distractor-like blobs: a coloured ellipse or box painted flat on what is there, off the box.
    # Flat: a knob stands out in depth, whatever its colour; raising the blobs as well taught the
    # model that a raised blob of a new colour is not a knob (lock 3's black ball: recall 0 %).
    for _ in range(int(rng.integers(0, 4))):
        size = rng.uniform(8, 45, 2)
        cx, cy = rng.uniform(0, w), rng.uniform(0, h)
        mask = np.zeros((h, w), np.uint8)
        if rng.random() < 0.5:
            cv2.ellipse(mask, (int(cx), int(cy)), (int(size[0] / 2), int(size[1] / 2)), float(rng.uniform(0, 180)), 0, 360, 1, -1)
        else:
            pts = cv2.boxPoints(((cx, cy), (float(size[0]), float(size[1])), float(rng.uniform(0, 180)))).astype(np.int32)
            cv2.fillConvexPoly(mask, pts, 1)
        m = mask.astype(bool) & ~keep
        if not m.any():
            continue
        rgb[m] = rng.integers(0, 256, 3, dtype=np.uint8)
    # Random erasing outside the margin around the box.
    if rng.random() < 0.3:
        ew, eh = int(rng.uniform(10, 60)), int(rng.uniform(10, 60))
        ex, ey = int(rng.uniform(0, w - ew)), int(rng.uniform(0, h - eh))
        region = np.zeros((h, w), bool)
        region[ey : ey + eh, ex : ex + ew] = True
        region &= ~keep
        rgb[region] = rng.integers(0, 256, (int(region.sum()), 3), dtype=np.uint8)
    # Another background outside the margin: a random smooth colour field blended in.
    if box is not None and rng.random() < 0.3:
        field = cv2.resize(rng.integers(0, 256, (4, 4, 3), dtype=np.uint8), (w, h), interpolation=cv2.INTER_CUBIC)
        alpha = rng.uniform(0.3, 0.8)
        out = ~keep
        rgb[out] = (alpha * field[out] + (1 - alpha) * rgb[out]).astype(np.uint8)
    # Depth noise and dropout.
    if rng.random() < 0.5:
        valid = depth > 0
        depth[valid] += rng.normal(0.0, rng.uniform(0.0005, 0.002), int(valid.sum())).astype(np.float32)
        drop = rng.random((h, w)) < rng.uniform(0.0, 0.02)
        depth[drop] = 0.0
    return Sample(rgb, depth, s.box, s.yaw, s.corners)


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


def augment(s: Sample, rng: np.random.Generator, photometric: str = "none", flips: bool = True, rotation: bool = False, principal: tuple[float, float] | None = None) -> Sample:
    """A randomly flipped (p = 0.5 each way), with ``rotation`` rolled (p = 0.7, uniform angle)
    about ``principal`` (default the image centre), and for ``colour``/``scene`` photometrically
    jittered copy; arrays come back contiguous (torch needs positive strides)."""
    if photometric not in PHOTOMETRIC:
        raise ValueError(f"unknown photometric augmentation '{photometric}' (expected one of {', '.join(PHOTOMETRIC)})")
    if flips and rng.random() < 0.5:
        s = hflip(s)
    if flips and rng.random() < 0.5:
        s = vflip(s)
    if rotation and rng.random() < 0.7:
        h, w = s.depth.shape
        s = rotate(s, float(rng.uniform(-math.pi, math.pi)), principal or (w / 2.0, h / 2.0))
    if photometric == "scene":
        s = scene_jitter(s, rng)
    if photometric == "knob" and rng.random() < 0.5:
        s = recolour_part(s, rng)
    if photometric == "surface" and rng.random() < 0.5:
        s = recolour_surface(s, rng)
    rgb = colour_jitter(s.rgb, rng) if photometric != "none" else s.rgb
    if photometric == "surface" and rng.random() < COLOUR_DROPOUT:
        rgb = np.full_like(rgb, 128)
    return Sample(np.ascontiguousarray(rgb), np.ascontiguousarray(s.depth), s.box, s.yaw, s.corners)


__all__ = ["PHOTOMETRIC", "Sample", "augment", "colour_jitter", "hflip", "recolour_part", "recolour_surface", "rotate", "scene_jitter", "vflip"]
