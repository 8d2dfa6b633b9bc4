"""The grasp detector inside the sidecar: a detect request runs it on the frame just rendered, so
the pixels never cross the process boundary twice. For a model of a bar handle, where it finds
nothing the bar proposals (``detector/proposals.py``) are added."""

from __future__ import annotations

import json
import logging
import time

import numpy as np

from ..messages import DETECTIONS_FAILED, DETECTIONS_NO_MODEL, DETECTIONS_OK, CameraFrame, Detections

log = logging.getLogger("ec_perception.sim.sidecar")


#: Bar proposals are added where no box of the model scores this much (the runtime's verified
#: threshold: below it a box counts for nothing).
PROPOSALS_BELOW = 0.2


def bar_prior(meta: dict) -> tuple[float, float] | None:
    """(length, grasp width) in m of the grasped part, from a model's dataset metadata, where the
    dataset learned that the part is a bar (its yaw cue is the part's own axis); else None."""
    try:
        cue = json.loads(meta.get("yaw_prior") or "{}").get("cue")
        length = float(json.loads(meta.get("knob_prior") or "{}").get("length") or 0.0)
        width = float(meta.get("grasp_width") or 0.0)
    except (TypeError, ValueError, AttributeError):
        return None
    return (length, width) if cue == "part_axis" and length > 0 and width > 0 else None


class DetectorHost:
    """The detector loaded from ``--model`` (none: every request answers ``DETECTIONS_NO_MODEL``)
    and the one ``Detections`` buffer its answers are written into."""

    def __init__(self, model: str | None, bar_proposals: bool = True, threads: int | None = None):
        self.detections = Detections()
        # Loaded before "ready": a wrong or corrupt model file fails the start with its reason.
        self.detector = None
        self.bar: tuple[float, float] | None = None
        if model:
            import torch

            from ..detector.infer import Detector

            if threads:
                torch.set_num_threads(max(1, threads))
            self.detector = Detector.load(model)
            log.info("detector loaded: %s (config %s)", model, self.detector.config)
            self.bar = bar_prior(self.detector.meta) if bar_proposals else None

    def detect(self, frame: CameraFrame, rgb: np.ndarray, depth: np.ndarray) -> Detections:
        """The boxes on ``frame`` (its ``rgb`` and ``depth`` views), stamped with its sequence number."""
        out = self.detections
        out.frame_seq, out.step, out.time = frame.frame_seq, frame.step, frame.time
        out.count, out.inference_us = 0, 0
        if self.detector is None:
            out.status = DETECTIONS_NO_MODEL
        else:
            start = time.perf_counter()
            try:
                found = self.detector.detect(rgb, depth)
            except Exception:  # reported to the runtime; the simulation goes on
                log.exception("detector failed on frame %d", out.frame_seq)
                out.status = DETECTIONS_FAILED
            else:
                if self.bar is not None and not any(d.score >= PROPOSALS_BELOW for d in found):
                    from ..detector.proposals import bar_proposals

                    found = list(found) + bar_proposals(depth, *self.bar)
                out.status = DETECTIONS_OK
                out.set_boxes(found)
            out.inference_us = int((time.perf_counter() - start) * 1e6)
        return out
