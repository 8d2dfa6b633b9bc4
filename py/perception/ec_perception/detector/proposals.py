"""Bar proposals: where the learned detector finds no box, the raised parts of the image shaped
like the demonstrated bar handle, as low-score detections for the runtime to verify.

A detector trained on one drawer's funnel does not find another drawer's bar (drawer 1's silver
bar on oak; drawer 2's gold bar on grey, tilted, shorter and thinner: no box in any view). The
bar's shape does transfer: a part standing out of the front (the depth's relief, ``relief.py``)
as long as the demonstrated one (the dataset's learned ``knob_prior.length``) and a few times
longer than wide. Each such part becomes a box of the label's size (a square of the
demonstrated grasp width) at its middle, with the finger axis across it, at ``SCORE``: below
the runtime's plain threshold, so it counts only where the runtime's own bar check (the
footprint in the depth) confirms it, as any low-score detection of a bar.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from ..half_turn import wrap_half_turn
from ..messages import Detection
from .relief import FOCAL_PX, relief

#: A proposal's score: above the runtime's verified threshold (0.2), below its plain one (0.5).
SCORE = 0.3
#: Raised by this share of the relief scale (1 cm of 5) or more.
RAISED = 0.5
#: A whole bar in view is this share of the learned length; a cut-off one may be shorter.
LENGTH_RANGE = (0.6, 1.5)
CUT_MIN_LENGTH = 0.3
#: At least this many times longer than wide.
MIN_ELONGATION = 2.5
#: Most proposals per frame, longest parts first.
MAX_PROPOSALS = 3


def bar_proposals(depth: np.ndarray, length_m: float, grasp_width_m: float, focal_px: float = FOCAL_PX) -> list[Detection]:
    """Boxes on the raised, bar-shaped parts of ``depth`` (H×W m, 0 = none); see the module docs."""
    if not (length_m > 0 and grasp_width_m > 0):
        return []
    h, w = depth.shape
    raised = (relief(depth, focal_px) > RAISED).astype(np.uint8)
    count, labels, stats, _ = cv2.connectedComponentsWithStats(raised, connectivity=8)
    found: list[tuple[float, Detection]] = []
    for k in range(1, count):
        if stats[k, cv2.CC_STAT_AREA] < 20:
            continue
        vv, uu = np.nonzero(labels == k)
        z = depth[vv, uu]
        keep = z > 0
        if keep.sum() < 20:
            continue
        vv, uu, z = vv[keep], uu[keep], z[keep].astype(np.float64)
        # The part's points in the camera frame, their principal axes: length and width in
        # metres (as a uniform rectangle's: √12 standard deviations), whatever the view's slant.
        points = np.stack([(uu - 0.5 * w) * z / focal_px, (vv - 0.5 * h) * z / focal_px, z])
        values, vectors = np.linalg.eigh(np.cov(points))
        long_m, wide_m = math.sqrt(12.0 * max(values[2], 0.0)), math.sqrt(12.0 * max(values[1], 1e-12))
        x, y, bw, bh = stats[k, :4]
        cut = x <= 1 or y <= 1 or x + bw >= w - 1 or y + bh >= h - 1
        low, high = LENGTH_RANGE
        if not ((CUT_MIN_LENGTH if cut else low) * length_m <= long_m <= high * length_m) or long_m / wide_m < MIN_ELONGATION:
            continue
        # The box at the part's middle, the fingers across its long axis (as it shows in the image).
        cu, cv, zc = float(uu.mean()), float(vv.mean()), float(np.median(z))
        axis = math.atan2(vectors[1, 2], vectors[0, 2])
        yaw = wrap_half_turn(axis + math.pi / 2)
        half = 0.5 * grasp_width_m * focal_px / zc
        box = (cu - half, cv - half, cu + half, cv + half)
        found.append((long_m, Detection(box, SCORE, math.cos(2 * yaw), math.sin(2 * yaw))))
    found.sort(key=lambda f: -f[0])
    return [d for _, d in found[:MAX_PROPOSALS]]


__all__ = ["SCORE", "bar_proposals"]
