"""Reading a vision dataset MCAP (docs/vision-dataset.md), exporting it as COCO, drawing it.

The file is read with the project's recovering reader (chunk CRCs checked; a cut-off file is
refused by name, since its ``dataset`` metadata is written last). A frame is every message with one
``log_time``; its PNGs stay compressed in memory and are decoded when asked for (``frame.rgb``,
``frame.depth``), so memory holds the compressed PNGs of a large dataset, not its float arrays. What does not fit
the contract raises :class:`DatasetError`, one line naming the file, what is wrong and what was
expected, because the person reading it is usually someone who just ran ``ec train detector``.

    ds = load_dataset("runs/vision/knob.mcap")
    f = ds.frames[0]; f.rgb, f.depth, f.label["box"], f.yaw, f.visible
    export_coco(ds, "coco/"); contact_sheet(ds, "sheet.png")
"""

from __future__ import annotations

import base64
import json
import math
import os
import struct
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from ..recording import RecordingError, read_recording
from .errors import DatasetError, check_image_out

FORMAT = "ec-vision-dataset/1"
IMAGE, DEPTH, CALIBRATION, ANNOTATIONS, POSE, LABEL = (
    "/camera/image",
    "/camera/depth",
    "/camera/calibration",
    "/camera/annotations",
    "/camera/pose",
    "/dataset/label",
)
#: Topics every frame has (the calibration is written once, before the first frame).
FRAME_TOPICS = (IMAGE, DEPTH, ANNOTATIONS, POSE, LABEL)
_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@dataclass
class Frame:
    """One labelled frame: the label as written (``ec.GraspLabel``) and the compressed images."""

    index: int
    log_time: int  # ns
    label: dict[str, Any]
    color_png: bytes = field(repr=False)
    depth_png: bytes = field(repr=False)
    depth_scale: float = 0.001
    pose: dict[str, Any] | None = field(default=None, repr=False)

    @property
    def visible(self) -> bool:
        return bool(self.label.get("visible"))

    @property
    def box(self) -> tuple[float, float, float, float] | None:
        b = self.label.get("box")
        return None if b is None else (float(b[0]), float(b[1]), float(b[2]), float(b[3]))

    @property
    def yaw(self) -> float | None:
        y = self.label.get("yaw")
        return None if y is None else float(y)

    @property
    def rgb(self) -> np.ndarray:
        """H×W×3 uint8 RGB."""
        img = cv2.imdecode(np.frombuffer(self.color_png, np.uint8), cv2.IMREAD_UNCHANGED)
        if img is None or img.ndim != 3:
            raise DatasetError(f"frame {self.index}: the colour PNG cannot be decoded as 8-bit RGB")
        return cv2.cvtColor(img, cv2.COLOR_BGRA2RGB if img.shape[2] == 4 else cv2.COLOR_BGR2RGB)

    @property
    def depth(self) -> np.ndarray:
        """H×W float32 metres along the optical axis (0 = no depth)."""
        img = cv2.imdecode(np.frombuffer(self.depth_png, np.uint8), cv2.IMREAD_UNCHANGED)
        if img is None or img.dtype != np.uint16 or img.ndim != 2:
            raise DatasetError(f"frame {self.index}: the depth PNG cannot be decoded as 16-bit grayscale")
        return img.astype(np.float32) * np.float32(self.depth_scale)


@dataclass
class Dataset:
    path: Path
    metadata: dict[str, str]
    frames: list[Frame]
    width: int
    height: int
    depth_scale: float
    calibration: dict[str, Any] | None = None
    complete: bool = True  # False for a cut-off file whose frames were recovered

    def __len__(self) -> int:
        return len(self.frames)

    @property
    def positives(self) -> int:
        return sum(f.visible for f in self.frames)


def _png_header(data: bytes) -> tuple[int, int, int, int] | None:
    """(width, height, bit depth, colour type) from the IHDR chunk, without decoding."""
    if len(data) < 33 or not data.startswith(_PNG_MAGIC) or data[12:16] != b"IHDR":
        return None
    w, h, bits, colour = struct.unpack(">IIBB", data[16:26])
    return w, h, bits, colour


def _image_bytes(path: Path, msg: Any, what: str, frame: int) -> bytes:
    body = msg.json()
    fmt = body.get("format")
    if fmt != "png":
        raise DatasetError(f"{path}: frame {frame}: {what} has format '{fmt}', expected 'png'")
    try:
        return base64.b64decode(body.get("data", ""), validate=True)
    except (ValueError, TypeError) as e:
        raise DatasetError(f"{path}: frame {frame}: {what} data is not base64 ({e})") from e


def _number(path: Path, meta: dict[str, str], key: str) -> float:
    try:
        return float(meta[key])
    except KeyError:
        raise DatasetError(f"{path}: the dataset metadata has no '{key}' (expected the intrinsics width, height, fx, fy, cx, cy and depth_scale)") from None
    except ValueError:
        raise DatasetError(f"{path}: the dataset metadata's '{key}' is '{meta[key]}', expected a number") from None


class InterruptedDatasetWarning(UserWarning):
    """The dataset's capture was interrupted (Ctrl-C) or cut off (kill -9): it holds fewer frames."""


def load_dataset(path: os.PathLike | str) -> Dataset:
    """Reads and checks a dataset MCAP; images stay PNG-compressed until a frame's ``rgb`` /
    ``depth`` is read. Raises :class:`DatasetError` with a one-line reason."""
    path = Path(path)
    if not path.exists():
        raise DatasetError(f"{path}: no such file")
    if path.is_dir():
        raise DatasetError(f"{path}: is a directory, expected a dataset MCAP file")
    try:
        rec = read_recording(path)
    except RecordingError as e:
        raise DatasetError(str(e).splitlines()[0]) from e
    meta = rec.metadata.get("dataset")
    if meta is None:
        if not rec.complete:
            raise DatasetError(f"{path}: the file was cut off before its 'dataset' metadata record (written last): rerun `ec augment vision`")
        raise DatasetError(f"{path}: no 'dataset' metadata record: not a vision dataset (expected one written by `ec augment vision`)")
    if meta.get("format") != FORMAT:
        raise DatasetError(f"{path}: dataset format '{meta.get('format')}', expected '{FORMAT}'")
    width, height = int(_number(path, meta, "width")), int(_number(path, meta, "height"))
    depth_scale = _number(path, meta, "depth_scale")
    if not rec.by_topic.get(LABEL):
        raise DatasetError(f"{path}: a dataset without labels: no '{LABEL}' messages (expected one per frame)")

    groups: dict[int, dict[str, Any]] = {}
    for m in rec.messages:
        if m.topic in FRAME_TOPICS:
            topics = groups.setdefault(m.log_time, {})
            if m.topic in topics:
                raise DatasetError(f"{path}: two '{m.topic}' messages at log time {m.log_time} ns (expected one per frame)")
            topics[m.topic] = m
    frames: list[Frame] = []
    times = sorted(groups)
    if not rec.complete:
        # A file cut off (kill -9, a full disk) mid-frame: its last frames lack some messages.
        while times and any(topic not in groups[times[-1]] for topic in FRAME_TOPICS):
            times.pop()
    for order, t in enumerate(times):
        topics = groups[t]
        label = topics[LABEL].json() if LABEL in topics else None
        n = int(label.get("index", order)) if isinstance(label, dict) else order
        missing = [topic for topic in FRAME_TOPICS if topic not in topics]
        if missing:
            raise DatasetError(f"{path}: frame {n} (log time {t} ns) has no {', '.join(missing)} message (expected all of {', '.join(FRAME_TOPICS)})")
        if not isinstance(label, dict) or "visible" not in label:
            raise DatasetError(f"{path}: frame {n}: the label is not an ec.GraspLabel with 'visible'")
        if label["visible"] and (label.get("box") is None or len(label["box"]) != 4 or label.get("yaw") is None):
            raise DatasetError(f"{path}: frame {n}: a visible label without 'box' [x1, y1, x2, y2] and 'yaw'")
        color = _image_bytes(path, topics[IMAGE], "the colour image", n)
        depth = _image_bytes(path, topics[DEPTH], "the depth image", n)
        for what, data, bits, colours in (("colour", color, 8, (2, 6)), ("depth", depth, 16, (0,))):
            header = _png_header(data)
            if header is None:
                raise DatasetError(f"{path}: frame {n}: the {what} image is not a PNG")
            w, h, b, c = header
            if (w, h) != (width, height):
                raise DatasetError(f"{path}: images of another size: frame {n}'s {what} image is {w}x{h}, the metadata says {width}x{height}")
            if b != bits or c not in colours:
                expected = "8-bit RGB" if what == "colour" else "16-bit grayscale (millimetres)"
                raise DatasetError(f"{path}: frame {n}: the {what} PNG is {b}-bit colour type {c}, expected {expected}")
        frames.append(Frame(n, t, label, color, depth, depth_scale, topics[POSE].json()))
    calibration = rec.by_topic[CALIBRATION][0].json() if rec.by_topic.get(CALIBRATION) else None
    if str(meta.get("interrupted", "false")).lower() == "true":
        how = "cut off" if not rec.complete else "interrupted"
        warnings.warn(f"{path}: the capture was {how}: {len(frames)} whole frames, fewer than asked for (rerun `ec augment vision` for the full set)", InterruptedDatasetWarning, stacklevel=2)
    return Dataset(path, dict(meta), frames, width, height, depth_scale, calibration, rec.complete)


def export_coco(dataset: Dataset, out_dir: os.PathLike | str) -> Path:
    """Writes ``annotations.json`` (COCO, category ``grasp``; each annotation also carries ``yaw``
    in radians and ``visible``) and the colour PNGs under ``images/`` (depth PNGs, 16-bit mm,
    under ``depth/``). Negatives are images without annotations. Returns the JSON's path."""
    out = Path(out_dir)
    (out / "images").mkdir(parents=True, exist_ok=True)
    (out / "depth").mkdir(parents=True, exist_ok=True)
    images, annotations = [], []
    for f in dataset.frames:
        name = f"{f.index:06d}.png"
        (out / "images" / name).write_bytes(f.color_png)  # already an RGB PNG: no re-encoding
        (out / "depth" / name).write_bytes(f.depth_png)
        image_id = f.index + 1
        images.append({"id": image_id, "file_name": f"images/{name}", "depth_file_name": f"depth/{name}", "width": dataset.width, "height": dataset.height})
        if f.visible and f.box is not None:
            x1, y1, x2, y2 = f.box
            annotations.append(
                {
                    "id": len(annotations) + 1,
                    "image_id": image_id,
                    "category_id": 1,
                    "bbox": [x1, y1, x2 - x1, y2 - y1],
                    "area": (x2 - x1) * (y2 - y1),
                    "iscrowd": 0,
                    "yaw": f.yaw,
                    "visible": True,
                }
            )
    coco = {
        "info": {"description": f"ec vision dataset {dataset.path.name}", "version": FORMAT, "dataset": dataset.metadata},
        "images": images,
        "annotations": annotations,
        "categories": [{"id": 1, "name": "grasp", "supercategory": "grasp"}],
    }
    path = out / "annotations.json"
    tmp = path.with_suffix(".json.partial")
    tmp.write_text(json.dumps(coco, indent=1))
    os.replace(tmp, path)
    return path


def draw_label(bgr: np.ndarray, frame: Frame, colour: tuple[int, int, int] = (0, 220, 0)) -> None:
    """Draws a frame's box, its yaw (a line through the centre along the finger axis) and, for a
    negative, a red border with the reason, onto a BGR image in place."""
    h, w = bgr.shape[:2]
    box = frame.box
    if frame.visible and box is not None:
        x1, y1, x2, y2 = box
        cv2.rectangle(bgr, (round(x1), round(y1)), (round(x2), round(y2)), colour, 1, cv2.LINE_AA)
        u, v = frame.label.get("center") or ((x1 + x2) / 2, (y1 + y2) / 2)
        psi = frame.yaw or 0.0
        r = 0.6 * max(x2 - x1, y2 - y1, 10.0)
        dx, dy = r * math.cos(psi), r * math.sin(psi)  # camera x right, y down = image u, v
        cv2.line(bgr, (round(u - dx), round(v - dy)), (round(u + dx), round(v + dy)), (0, 220, 255), 1, cv2.LINE_AA)
        cv2.circle(bgr, (round(u), round(v)), 2, (0, 220, 255), -1, cv2.LINE_AA)
    else:
        if box is not None:
            x1, y1, x2, y2 = box
            cv2.rectangle(bgr, (round(x1), round(y1)), (round(x2), round(y2)), (0, 0, 200), 1, cv2.LINE_AA)
        cv2.rectangle(bgr, (0, 0), (w - 1, h - 1), (0, 0, 230), 3)
        _text(bgr, f"negative: {frame.label.get('reason', '?')}", (6, h - 8))


def _text(bgr: np.ndarray, text: str, org: tuple[int, int]) -> None:
    cv2.putText(bgr, text, org, cv2.FONT_HERSHEY_SIMPLEX, 0.42, (0, 0, 0), 2, cv2.LINE_AA)
    cv2.putText(bgr, text, org, cv2.FONT_HERSHEY_SIMPLEX, 0.42, (255, 255, 255), 1, cv2.LINE_AA)


def contact_sheet(dataset: Dataset, out_png: os.PathLike | str, columns: int = 8, rows: int = 4, seed: int = 0) -> Path:
    """A grid of ``columns × rows`` frames spread evenly over the dataset (one drawn at random
    from each equal slice, so the whole funnel shows, near and far), labels drawn."""
    if columns < 1 or rows < 1:
        raise ValueError(f"a contact sheet needs columns and rows >= 1, got {columns}x{rows}")
    n = len(dataset.frames)
    k = min(n, columns * rows)
    rng = np.random.default_rng(seed)
    edges = np.linspace(0, n, k + 1)
    picks = [int(rng.integers(int(a), max(int(a) + 1, int(b)))) for a, b in zip(edges[:-1], edges[1:])]
    w, h, gap = dataset.width, dataset.height, 2
    rows_used = math.ceil(k / columns) if k else 1
    sheet = np.full((rows_used * (h + gap) + gap, min(columns, max(k, 1)) * (w + gap) + gap, 3), 40, np.uint8)
    for i, idx in enumerate(picks):
        f = dataset.frames[idx]
        tile = cv2.cvtColor(f.rgb, cv2.COLOR_RGB2BGR)
        draw_label(tile, f)
        yaw = f" yaw {math.degrees(f.yaw):.0f} deg" if f.visible and f.yaw is not None else ""
        _text(tile, f"#{f.index}{yaw}", (6, 16))
        r, c = divmod(i, columns)
        y0, x0 = gap + r * (h + gap), gap + c * (w + gap)
        sheet[y0 : y0 + h, x0 : x0 + w] = tile
    out = Path(out_png)
    check_image_out(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(out), sheet):
        raise OSError(f"{out}: cv2 could not write the PNG")
    return out


__all__ = ["Dataset", "DatasetError", "Frame", "FORMAT", "contact_sheet", "draw_label", "export_coco", "load_dataset"]
