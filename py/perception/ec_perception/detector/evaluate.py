"""How well a model finds the grasp: the numbers the robot depends on, per frame's TOP box.

The robot acts on the best box only, so every metric is about it: on a positive it must overlap the
label (IoU ≥ 0.5) with a score at or above the threshold (recall); on a negative any top box at or
above the threshold is a false positive ("nothing detected" is the right answer there and triggers
the search). Centre error is measured against the label's ``center`` — the projected grasp
position the robot deprojects — and yaw error modulo 180° (the gripper's symmetry).

Two yaws are scored: the yaw head's (``yaw_error_deg_*``) and the grasp loop's estimate
(``estimate_yaw_error_deg_*``): the depth geometry around the box with the model card's learned
prior where it is believable, else the head — computed by the runtime's own code
(``ec_runtime.grasp_estimate``), so the evaluation measures what the robot would use. Both are also
given per band of camera distance (5 cm, 0.10–0.50 m; the label's depth), where a funnel that ties
yaw to height or a model that remembers its path shows.
"""

from __future__ import annotations

import math
import os
import statistics
import time
from collections.abc import Iterable
from typing import Any

import numpy as np

import json
from pathlib import Path

from ..half_turn import double_angle, half_turn_error
from .augment import Sample, rotate
from .dataset import Frame, load_dataset
from .infer import Detector

#: Camera-distance bands (m) of the per-band report.
BANDS = tuple(round(0.10 + 0.05 * i, 2) for i in range(9))

KEYS = (
    "frames",
    "positives",
    "negatives",
    "score_threshold",
    "recall",
    "matched",
    "false_positive_rate",
    "false_positives",
    "center_error_px_median",
    "center_error_px_p90",
    "yaw_error_deg_median",
    "yaw_error_deg_p90",
    "estimate_yaw_error_deg_median",
    "estimate_yaw_error_deg_p90",
    "estimate_yaw_believable",
    "localised",
    "estimate_position_error_mm_median",
    "estimate_position_error_mm_p90",
    "bands",
    "inference_ms_median",
    "inference_ms_mean",
    "estimate_ms_median",
)


def iou(a: tuple[float, ...], b: tuple[float, ...]) -> float:
    w = min(a[2], b[2]) - max(a[0], b[0])
    h = min(a[3], b[3]) - max(a[1], b[1])
    if w <= 0 or h <= 0:
        return 0.0
    inter = w * h
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / union if union > 0 else 0.0


def yaw_error_deg(a: float, b: float) -> float:
    """|a − b| modulo 180°, in [0, 90]."""
    return math.degrees(half_turn_error(a, b))


def _percentile(values: list[float], q: float) -> float | None:
    return float(np.percentile(values, q)) if values else None


class LoopYaw:
    """The grasp loop's yaw for one detection on one frame (see the module docs); ``None`` where
    ``ec_runtime`` or the frame's camera pose is missing."""

    def __init__(self, card: dict[str, Any] | None, intrinsics: tuple[float, float, float, float, int, int]):
        prior = (card or {}).get("yaw_prior") or {}
        self.offset = prior.get("offset")
        self.cue = prior.get("cue")
        self.grasp_pose = (card or {}).get("grasp_pose")
        self.below_top = ((card or {}).get("knob_prior") or {}).get("below_top")
        self.part_length = ((card or {}).get("knob_prior") or {}).get("length")
        self.below = float((card or {}).get("grasp_below_surface") or 0.0)
        self.width = float((card or {}).get("grasp_width") or 0.0)
        self.intrinsics = intrinsics
        try:
            import ec_runtime

            self._estimate = ec_runtime.grasp_estimate
        except ImportError:
            self._estimate = None

    @property
    def available(self) -> bool:
        return self._estimate is not None and self.width > 0

    def __call__(self, frame: Frame, depth: np.ndarray, box: tuple[float, ...], yaw: float) -> dict[str, Any] | None:
        pose = frame_camera_pose(frame)
        if not self.available or pose is None:
            return None
        return self._estimate(
            np.ascontiguousarray(depth, dtype="<f4").tobytes(),
            self.intrinsics,
            pose,
            list(box),
            *double_angle(yaw),
            self.below,
            self.width,
            self.offset,
            self.below_top,
            self.cue,
            self.grasp_pose,
            self.part_length,
        )


def frame_camera_pose(frame: Frame) -> list[float] | None:
    """(x, y, z, qw, qx, qy, qz) of the frame's camera in the base frame (``foxglove.PoseInFrame``)."""
    pose = (frame.pose or {}).get("pose")
    if not pose:
        return None
    p, q = pose["position"], pose["orientation"]
    return [p["x"], p["y"], p["z"], q["w"], q["x"], q["y"], q["z"]]


def label_position(frame: Frame, intrinsics: tuple[float, float, float, float, int, int]) -> np.ndarray | None:
    """The labelled grasp position in the base frame: the label's centre pixel at its depth, through
    the camera pose."""
    pose, centre, depth = frame_camera_pose(frame), frame.label.get("center"), frame.label.get("depth")
    if pose is None or centre is None or depth is None:
        return None
    fx, fy, cx, cy = intrinsics[:4]
    p = np.array([(centre[0] - cx) / fx * depth, (centre[1] - cy) / fy * depth, depth])
    return rotation_matrix(pose) @ p + np.array(pose[:3])


def rotation_matrix(pose: list[float]) -> np.ndarray:
    """The 3×3 rotation of a pose (x, y, z, qw, qx, qy, qz) (unit quaternion)."""
    w, x, y, z = pose[3:]
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


#: An estimate this close (m) to the labelled grasp position counts as localised: the grasp
#: judge's position tolerance.
LOCALISED_M = 0.012


def _band(depth: float | None) -> float | None:
    if depth is None:
        return None
    for lo in reversed(BANDS):
        if depth >= lo:
            return lo if depth < lo + 0.05 else None
    return None


def evaluate_frames(detector: Detector, frames: Iterable[Frame], score_threshold: float = 0.5, loop_yaw: LoopYaw | None = None) -> dict[str, Any]:
    """The metrics of :data:`KEYS` over ``frames`` (JSON-serialisable; ``None`` where undefined,
    e.g. no positives)."""
    positives = negatives = matched = false_positives = believable = 0
    center_errors: list[float] = []
    yaw_errors: list[float] = []
    estimate_errors: list[float] = []
    bands: dict[float, dict[str, Any]] = {b: {"positives": 0, "matched": 0, "localised": 0, "head": [], "estimate": []} for b in BANDS}
    localised = 0
    position_errors: list[float] = []
    times_ms: list[float] = []
    estimate_ms: list[float] = []
    for f in frames:
        rgb, depth = f.rgb, f.depth
        start = time.perf_counter()
        found = detector.detect(rgb, depth)
        times_ms.append((time.perf_counter() - start) * 1e3)
        top = found[0] if found and found[0].score >= score_threshold else None
        if f.visible and f.box is not None:
            positives += 1
            band = bands.get(_band(f.label.get("depth")))
            if band is not None:
                band["positives"] += 1
            # The loop's estimate from the top box, once: scored for position whatever the box's
            # overlap with the label, for yaw where it matches.
            estimate = None
            if top is not None and loop_yaw is not None:
                start = time.perf_counter()
                estimate = loop_yaw(f, depth, top.box, top.yaw)
                if estimate is not None:
                    estimate_ms.append((time.perf_counter() - start) * 1e3)
            truth = label_position(f, loop_yaw.intrinsics) if estimate is not None else None
            if truth is not None:
                error = float(np.linalg.norm(np.asarray(estimate["position"]) - truth))
                position_errors.append(error * 1e3)
                if error <= LOCALISED_M:
                    localised += 1
                    if band is not None:
                        band["localised"] += 1
            if top is not None and iou(top.box, f.box) >= 0.5:
                matched += 1
                u, v = f.label.get("center") or ((f.box[0] + f.box[2]) / 2, (f.box[1] + f.box[3]) / 2)
                cu, cv = top.center
                center_errors.append(math.hypot(cu - u, cv - v))
                if band is not None:
                    band["matched"] += 1
                if f.yaw is not None:
                    yaw_errors.append(yaw_error_deg(top.yaw, f.yaw))
                    if band is not None:
                        band["head"].append(yaw_errors[-1])
                    if estimate is not None:
                        believable += bool(estimate["believable"])
                        estimate_errors.append(yaw_error_deg(estimate["yaw"], f.yaw))
                        if band is not None:
                            band["estimate"].append(estimate_errors[-1])
        else:
            negatives += 1
            false_positives += top is not None
    band_rows = [
        {
            "distance_m": [lo, round(lo + 0.05, 2)],
            "positives": b["positives"],
            "recall": b["matched"] / b["positives"] if b["positives"] else None,
            "localised": b["localised"] / b["positives"] if b["positives"] else None,
            "yaw_error_deg_median": _percentile(b["head"], 50),
            "yaw_error_deg_p90": _percentile(b["head"], 90),
            "estimate_yaw_error_deg_median": _percentile(b["estimate"], 50),
            "estimate_yaw_error_deg_p90": _percentile(b["estimate"], 90),
        }
        for lo, b in bands.items()
    ]
    return {
        "frames": positives + negatives,
        "positives": positives,
        "negatives": negatives,
        "score_threshold": score_threshold,
        "recall": matched / positives if positives else None,
        "matched": matched,
        "false_positive_rate": false_positives / negatives if negatives else None,
        "false_positives": false_positives,
        "center_error_px_median": _percentile(center_errors, 50),
        "center_error_px_p90": _percentile(center_errors, 90),
        "yaw_error_deg_median": _percentile(yaw_errors, 50),
        "yaw_error_deg_p90": _percentile(yaw_errors, 90),
        "estimate_yaw_error_deg_median": _percentile(estimate_errors, 50),
        "estimate_yaw_error_deg_p90": _percentile(estimate_errors, 90),
        "estimate_yaw_believable": believable / len(estimate_errors) if estimate_errors else None,
        "localised": localised / positives if positives and loop_yaw is not None and loop_yaw.available else None,
        "estimate_position_error_mm_median": _percentile(position_errors, 50),
        "estimate_position_error_mm_p90": _percentile(position_errors, 90),
        "bands": band_rows,
        "inference_ms_median": statistics.median(times_ms) if times_ms else None,
        "inference_ms_mean": statistics.fmean(times_ms) if times_ms else None,
        "estimate_ms_median": statistics.median(estimate_ms) if estimate_ms else None,
    }


def read_card(model_path: os.PathLike | str) -> dict[str, Any] | None:
    """The model card ``<model>.json`` written by ``ec train detector`` (None if absent)."""
    path = Path(f"{model_path}.json")
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


class RolledFrame:
    """A frame as a camera rolled about its optical axis would have seen it: colour and depth
    turned by ``angle`` about the principal point, the label's box (from its corners), yaw and
    centre turned with them, and the camera pose rolled by −angle (exact for fx = fy; see
    ``augment.rotate``). A model that reads the yaw follows the roll; one that remembers the funnel's
    path does not. A label turned out of the image becomes a negative."""

    def __init__(self, frame: Frame, angle: float, principal: tuple[float, float]):
        corners = frame.label.get("corners") if frame.visible else None
        s = rotate(Sample(frame.rgb, frame.depth, frame.box, frame.yaw, None if not corners else np.asarray(corners, float)), angle, principal)
        self.rgb, self.depth, self.box, self.yaw = s.rgb, s.depth, s.box, s.yaw
        self.visible = s.box is not None
        label = dict(frame.label)
        if frame.visible and s.box is not None and label.get("center") is not None:
            c, sn = math.cos(angle), math.sin(angle)
            du, dv = label["center"][0] - principal[0], label["center"][1] - principal[1]
            label["center"] = [principal[0] + c * du - sn * dv, principal[1] + sn * du + c * dv]
        label.update(visible=self.visible, yaw=self.yaw)
        self.label = label
        self.pose = _rolled_pose(frame.pose, angle)


def _rolled_pose(pose: dict[str, Any] | None, angle: float) -> dict[str, Any] | None:
    """``foxglove.PoseInFrame`` with its orientation turned by −angle about its own z axis."""
    if not pose or "pose" not in pose:
        return pose
    q = pose["pose"]["orientation"]
    w, x, y, z = q["w"], q["x"], q["y"], q["z"]
    hw, hz = math.cos(-angle / 2), math.sin(-angle / 2)  # (w, 0, 0, z) of Rz(−angle)
    rolled = {"w": w * hw - z * hz, "x": x * hw + y * hz, "y": y * hw - x * hz, "z": z * hw + w * hz}
    return {**pose, "pose": {**pose["pose"], "orientation": rolled}}


def evaluate(model_path: os.PathLike | str, dataset_path: os.PathLike | str, score_threshold: float = 0.5, rotate_deg: float | None = None) -> dict[str, Any]:
    """Runs the model file on every frame of the dataset MCAP (each rolled by ``rotate_deg``, if
    given, see :class:`RolledFrame`); see :func:`evaluate_frames`."""
    detector = Detector.load(model_path)
    dataset = load_dataset(dataset_path)
    m = dataset.metadata
    intrinsics = (float(m["fx"]), float(m["fy"]), float(m["cx"]), float(m["cy"]), dataset.width, dataset.height)
    frames: Iterable[Any] = dataset.frames
    if rotate_deg is not None:
        frames = (RolledFrame(f, math.radians(rotate_deg), (intrinsics[2], intrinsics[3])) for f in dataset.frames)
    result = evaluate_frames(detector, frames, score_threshold, LoopYaw(read_card(model_path), intrinsics))
    result.update(model=str(model_path), dataset=str(dataset_path), config=detector.config, input=detector.input, rotate_deg=rotate_deg)
    return result


def format_table(result: dict[str, Any]) -> str:
    """The human-readable form of :func:`evaluate`'s result."""

    def num(v: Any, fmt: str) -> str:
        return "-" if v is None else format(v, fmt)

    rows = [
        ("model", f"{result.get('model', '?')} (config {result.get('config', '?')}, input {result.get('input', '?')})"),
        ("dataset", f"{result.get('dataset', '?')}: {result['frames']} frames, {result['positives']} positives, {result['negatives']} negatives"),
        ("score threshold", num(result["score_threshold"], ".2f")),
        ("recall @ IoU 0.5 (top box)", f"{num(result['recall'], '.1%')} ({result['matched']}/{result['positives']})"),
        ("false positives (negatives)", f"{num(result['false_positive_rate'], '.1%')} ({result['false_positives']}/{result['negatives']})"),
        ("centre error px (median, p90)", f"{num(result['center_error_px_median'], '.1f')}, {num(result['center_error_px_p90'], '.1f')}"),
        ("yaw head error deg (median, p90)", f"{num(result['yaw_error_deg_median'], '.1f')}, {num(result['yaw_error_deg_p90'], '.1f')}"),
        (
            "loop yaw error deg (median, p90)",
            f"{num(result['estimate_yaw_error_deg_median'], '.1f')}, {num(result['estimate_yaw_error_deg_p90'], '.1f')} (geometry believable on {num(result['estimate_yaw_believable'], '.0%')})",
        ),
        ("inference ms (median, mean)", f"{num(result['inference_ms_median'], '.1f')}, {num(result['inference_ms_mean'], '.1f')}"),
        ("grasp estimate ms (median)", num(result.get("estimate_ms_median"), ".1f")),
        (
            "localised (loop within 12 mm)",
            f"{num(result.get('localised'), '.1%')}; position error mm (median, p90) "
            f"{num(result.get('estimate_position_error_mm_median'), '.1f')}, {num(result.get('estimate_position_error_mm_p90'), '.1f')}",
        ),
    ]
    width = max(len(k) for k, _ in rows)
    lines = [f"{k:<{width}}  {v}" for k, v in rows]
    lines.append("by camera distance (m): positives, recall, localised, yaw head / loop median and p90 (deg)")
    for b in result.get("bands", []):
        if b["positives"]:
            lines.append(
                f"  {b['distance_m'][0]:.2f}-{b['distance_m'][1]:.2f}  {b['positives']:4d}  {num(b['recall'], '6.1%')}  {num(b['localised'], '6.1%')}"
                f"  {num(b['yaw_error_deg_median'], '5.1f')} {num(b['yaw_error_deg_p90'], '5.1f')}"
                f" / {num(b['estimate_yaw_error_deg_median'], '5.1f')} {num(b['estimate_yaw_error_deg_p90'], '5.1f')}"
            )
    return "\n".join(lines)


__all__ = ["BANDS", "KEYS", "LoopYaw", "RolledFrame", "evaluate", "evaluate_frames", "format_table", "frame_camera_pose", "iou", "label_position", "read_card", "rotation_matrix", "yaw_error_deg"]
