"""Relief: how far each pixel stands toward the camera out of the surface around it.

A handle bar on a drawer front, or a knob on its housing, is a narrow part raised from a wider
surface — whatever its colour, the colour of the surface, the light or the background. The
relief image is the depth image's black top-hat: a grey closing (the near, narrow parts filled in
with the surface around them) minus the depth, so it is zero on wide surfaces and on step edges
(a front against the floor far behind it) and equals the height of what stands out of them.

The closing's window is metric: ``WINDOW_M`` at the image's median depth, wider than a bar or a
knob (2–3 cm) and narrower than the front or housing they stand on. It is computed at half
resolution (the window is 5–80 px; a closing at full size costs 30–130 ms) and scaled by
``SCALE_M`` into [0, 1].
"""

from __future__ import annotations

import cv2
import numpy as np

#: The closing's window at the image's median depth (m).
WINDOW_M = 0.06
#: Relief of this height (m) or more is 1.
SCALE_M = 0.05
#: The wrist camera's focal length (px) at the detector's 320×240 input (sim/world.py ``FX``):
#: what turns the metric window into pixels.
FOCAL_PX = 308.0
#: Where the depth image has no depth (0), the surface is taken as this far (m): beyond it.
FAR_M = 1.5


def relief(depth: np.ndarray, focal_px: float = FOCAL_PX) -> np.ndarray:
    """H×W float32 in [0, 1] from an H×W depth image in metres (0 = no depth)."""
    h, w = depth.shape
    d = np.where(np.isfinite(depth) & (depth > 0), depth, FAR_M).astype(np.float32)
    small = cv2.resize(d, (max(1, w // 2), max(1, h // 2)), interpolation=cv2.INTER_NEAREST)
    z = float(np.median(small))
    k = int(np.clip(round(focal_px * WINDOW_M / max(z, 1e-3) / 2.0), 3, 81)) | 1
    closed = cv2.morphologyEx(small, cv2.MORPH_CLOSE, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k)))
    r = np.clip((closed - small) / SCALE_M, 0.0, 1.0)
    return cv2.resize(r, (w, h), interpolation=cv2.INTER_LINEAR)


__all__ = ["FAR_M", "FOCAL_PX", "SCALE_M", "WINDOW_M", "relief"]
