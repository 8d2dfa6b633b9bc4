"""Loading a model file and running it on one frame: what the sidecar calls per detect request.

The file is read once with ``torch.load(..., weights_only=True)``: a model file is data, and a file
that would need code unpickled to load is refused, never run. Everything that is not a model file
of ours raises :class:`ModelFileError` with one line naming the file and the reason, so a wrong
``--model`` fails the sidecar's start instead of its first detect request.

    det = Detector.load("runs/models/knob.pt", expect_config="fast")
    for d in det.detect(rgb, depth):        # best score first
        d.box, d.score, d.yaw
"""

from __future__ import annotations

import os
import pickle
import pickletools
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from ..messages import Detection
from .errors import ModelFileError
from .model import CONFIGS, INPUTS, build_model, to_input

FORMAT = "ec-grasp-detector/1"
_CODE_OPS = {"GLOBAL", "STACK_GLOBAL", "INST", "OBJ", "REDUCE", "NEWOBJ", "NEWOBJ_EX", "BUILD"}


def _needs_code(path: Path) -> bool:
    """Whether a plain (non-zip) pickle would import or call something when unpickled. The whole
    stream must parse as a pickle: random bytes can hold a code opcode before they stop making sense."""
    try:
        with open(path, "rb") as f:
            names = {op.name for op, _, _ in pickletools.genops(f)}
    except Exception:  # not a pickle at all, or cut off: not "code" as far as we can tell
        return False
    return bool(names & _CODE_OPS)


def _read(path: Path) -> Any:
    if not path.exists():
        raise ModelFileError(f"{path}: no such file")
    if path.is_dir():
        raise ModelFileError(f"{path}: is a directory, expected a model file")
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as e:
        if "Unsupported global" in str(e) or _needs_code(path):
            raise ModelFileError(f"{path}: refused: the file would need unpickling of code; only plain weights files are loaded") from None
        raise ModelFileError(f"{path}: not a model file (a pickle torch's weights-only loader cannot read)") from None
    except RuntimeError as e:
        if "zip archive" in str(e) or "PytorchStreamReader" in str(e):
            raise ModelFileError(f"{path}: not a model file, or a corrupt or truncated one (torch cannot read it as a zip archive)") from None
        raise ModelFileError(f"{path}: not a model file ({str(e).splitlines()[0]})") from None
    except (EOFError, KeyError, ValueError, OSError, IndexError, TypeError, AttributeError) as e:
        what = "it is empty" if isinstance(e, EOFError) and path.stat().st_size == 0 else f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else 'unreadable'}"
        raise ModelFileError(f"{path}: not a model file ({what})") from None


def _load_weights(path: Path, model: nn.Module, state: Any, config: str, input: str) -> None:
    what = f"config '{config}' (input '{input}')"
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise ModelFileError(f"{path}: its 'state_dict' is not a dict of tensors")
    try:
        missing, unexpected = model.load_state_dict(state, strict=False)
    except RuntimeError as e:
        lines = [ln.strip() for ln in str(e).splitlines() if "size mismatch" in ln]
        raise ModelFileError(f"{path}: the weights do not fit {what}: {lines[0] if lines else str(e).splitlines()[0]}") from None
    if missing or unexpected:
        parts = []
        if missing:
            parts.append(f"{len(missing)} missing (e.g. {missing[0]})")
        if unexpected:
            parts.append(f"{len(unexpected)} unexpected (e.g. {unexpected[0]})")
        raise ModelFileError(f"{path}: the weights do not fit {what}: {', '.join(parts)} tensors")


class Detector:
    """A model in eval mode with its file's ``config``, ``input``, ``image_size`` and ``meta``."""

    def __init__(self, model: nn.Module, config: str, input: str, meta: dict[str, Any] | None = None, image_size: tuple[int, int] = (240, 320), path: Path | None = None):
        self.model = model.eval()
        self.config, self.input, self.meta, self.image_size, self.path = config, input, meta or {}, image_size, path

    @classmethod
    def load(cls, path: os.PathLike | str, expect_config: str | None = None) -> "Detector":
        """Reads a model file (weights only); raises :class:`ModelFileError` with the reason."""
        path = Path(path)
        data = _read(path)
        if not isinstance(data, dict) or data.get("format") != FORMAT:
            found = f"format '{data.get('format')}'" if isinstance(data, dict) and "format" in data else f"a {type(data).__name__} without 'format'"
            raise ModelFileError(f"{path}: not a model file of ours ({found}, expected format '{FORMAT}')")
        config, input = data.get("config"), data.get("input", "rgb")
        if config not in CONFIGS:
            raise ModelFileError(f"{path}: unknown config '{config}' (expected one of {', '.join(CONFIGS)})")
        if input not in INPUTS:
            raise ModelFileError(f"{path}: unknown input '{input}' (expected one of {', '.join(INPUTS)})")
        if expect_config is not None and config != expect_config:
            raise ModelFileError(f"{path}: model is config '{config}', expected '{expect_config}'")
        if "state_dict" not in data:
            raise ModelFileError(f"{path}: the model file has no 'state_dict'")
        model = build_model(config, input)
        _load_weights(path, model, data["state_dict"], config, input)
        size = data.get("image_size") or [240, 320]
        meta = data.get("meta") if isinstance(data.get("meta"), dict) else {}
        return cls(model, config, input, meta, (int(size[0]), int(size[1])), path)

    def detect(self, rgb: np.ndarray, depth: np.ndarray | None = None) -> list[Detection]:
        """Boxes on one frame (H×W×3 uint8 RGB, H×W float32 depth in m), best score first; an
        empty list is "nothing detected", a first-class answer."""
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            raise ValueError(f"detect needs an H×W×3 uint8 RGB image, got {rgb.dtype} {rgb.shape}")
        if depth is not None and depth.shape != rgb.shape[:2]:
            raise ValueError(f"the depth image is {depth.shape}, the colour image {rgb.shape[:2]}")
        if self.model.training:
            self.model.eval()
        with torch.inference_mode():
            out = self.model([to_input(rgb, depth, self.input)])[0]
            boxes, scores, cs = out["boxes"].tolist(), out["scores"].tolist(), out["yaw_cs"].tolist()
        found = [Detection((b[0], b[1], b[2], b[3]), s, c[0], c[1]) for b, s, c in zip(boxes, scores, cs)]
        found.sort(key=lambda d: -d.score)  # NMS already orders them; cheap insurance
        return found


__all__ = ["Detection", "Detector", "FORMAT", "ModelFileError"]
