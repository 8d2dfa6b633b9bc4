"""How well a model finds the grasp: the numbers the robot depends on, per frame's TOP box.

The robot acts on the best box only, so every metric is about it: on a positive it must overlap the
label (IoU ≥ 0.5) with a score at or above the threshold (recall); on a negative any top box at or
above the threshold is a false positive ("nothing detected" is the right answer there and triggers
the search). Centre error is measured against the label's ``center`` — the projected grasp
position the robot deprojects — and yaw error modulo 180° (the gripper's symmetry).
"""

from __future__ import annotations

import math
import os
import statistics
import time
from collections.abc import Iterable
from typing import Any

import numpy as np

from .dataset import Frame, load_dataset
from .infer import Detector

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
    "inference_ms_median",
    "inference_ms_mean",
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
    d = abs(a - b) % math.pi
    return math.degrees(min(d, math.pi - d))


def _percentile(values: list[float], q: float) -> float | None:
    return float(np.percentile(values, q)) if values else None


def evaluate_frames(detector: Detector, frames: Iterable[Frame], score_threshold: float = 0.5) -> dict[str, Any]:
    """The metrics of :data:`KEYS` over ``frames`` (JSON-serialisable; ``None`` where undefined,
    e.g. no positives)."""
    positives = negatives = matched = false_positives = 0
    center_errors: list[float] = []
    yaw_errors: list[float] = []
    times_ms: list[float] = []
    for f in frames:
        rgb, depth = f.rgb, f.depth
        start = time.perf_counter()
        found = detector.detect(rgb, depth)
        times_ms.append((time.perf_counter() - start) * 1e3)
        top = found[0] if found and found[0].score >= score_threshold else None
        if f.visible and f.box is not None:
            positives += 1
            if top is not None and iou(top.box, f.box) >= 0.5:
                matched += 1
                u, v = f.label.get("center") or ((f.box[0] + f.box[2]) / 2, (f.box[1] + f.box[3]) / 2)
                cu, cv = top.center
                center_errors.append(math.hypot(cu - u, cv - v))
                if f.yaw is not None:
                    yaw_errors.append(yaw_error_deg(top.yaw, f.yaw))
        else:
            negatives += 1
            false_positives += top is not None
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
        "inference_ms_median": statistics.median(times_ms) if times_ms else None,
        "inference_ms_mean": statistics.fmean(times_ms) if times_ms else None,
    }


def evaluate(model_path: os.PathLike | str, dataset_path: os.PathLike | str, score_threshold: float = 0.5) -> dict[str, Any]:
    """Runs the model file on every frame of the dataset MCAP; see :func:`evaluate_frames`."""
    detector = Detector.load(model_path)
    dataset = load_dataset(dataset_path)
    result = evaluate_frames(detector, dataset.frames, score_threshold)
    result.update(model=str(model_path), dataset=str(dataset_path), config=detector.config, input=detector.input)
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
        ("yaw error deg (median, p90)", f"{num(result['yaw_error_deg_median'], '.1f')}, {num(result['yaw_error_deg_p90'], '.1f')}"),
        ("inference ms (median, mean)", f"{num(result['inference_ms_median'], '.1f')}, {num(result['inference_ms_mean'], '.1f')}"),
    ]
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{width}}  {v}" for k, v in rows)


__all__ = ["KEYS", "evaluate", "evaluate_frames", "format_table", "iou", "yaw_error_deg"]
