"""The grasp detector inside the sidecar: a detect request runs it on the frame just rendered, so
the pixels never cross the process boundary twice."""

from __future__ import annotations

import logging
import time

import numpy as np

from ..messages import DETECTIONS_FAILED, DETECTIONS_NO_MODEL, DETECTIONS_OK, CameraFrame, Detections

log = logging.getLogger("ec_perception.sim.sidecar")


class DetectorHost:
    """The detector loaded from ``--model`` (none: every request answers ``DETECTIONS_NO_MODEL``)
    and the one ``Detections`` buffer its answers are written into."""

    def __init__(self, model: str | None):
        self.detections = Detections()
        # Loaded before "ready": a wrong or corrupt model file fails the start with its reason.
        self.detector = None
        if model:
            from ..detector.infer import Detector

            self.detector = Detector.load(model)
            log.info("detector loaded: %s (config %s)", model, self.detector.config)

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
                out.status = DETECTIONS_OK
                out.set_boxes(found)
            out.inference_us = int((time.perf_counter() - start) * 1e6)
        return out
