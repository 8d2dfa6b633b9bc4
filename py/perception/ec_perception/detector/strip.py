"""A strip of wrist-camera frames from grasp-trial recordings with the detections drawn (one row
per recording, frames spread evenly over its looks), for the README; and a trial's frames as an
animated GIF (the report's clips): the wrist camera, beside the third-person view where one was
recorded."""

from __future__ import annotations

import base64
from pathlib import Path

import cv2
import numpy as np

from ..recording import read_recording
from .errors import DatasetError, check_image_out


def _frames(path: Path, topic: str = "/camera/image") -> list[tuple[float, np.ndarray, dict]]:
    """(time, BGR image, annotations) of every image on ``topic`` (the wrist camera's, or the
    third-person ``/camera/view``, which has no annotations)."""
    rec = read_recording(path, [topic, "/camera/annotations"])
    images = {m.log_time: m for m in rec.messages if m.topic == topic}
    notes = {m.log_time: m for m in rec.messages if m.topic == "/camera/annotations"}
    out = []
    for t in sorted(images):
        data = base64.b64decode(images[t].json()["data"])
        bgr = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
        out.append((t * 1e-9, bgr, notes[t].json() if t in notes else {}))
    return out


def _draw(bgr: np.ndarray, annotations: dict) -> np.ndarray:
    img = bgr.copy()
    for p in annotations.get("points", []):
        pts = np.array([[q["x"], q["y"]] for q in p["points"]], np.int32)
        c = p.get("outline_color", {"r": 1, "g": 0, "b": 0})
        cv2.polylines(img, [pts], True, (int(255 * c["b"]), int(255 * c["g"]), int(255 * c["r"])), 2)
    for t in annotations.get("texts", []):
        pos = (int(t["position"]["x"]), max(10, int(t["position"]["y"])))
        cv2.putText(img, t["text"], pos, cv2.FONT_HERSHEY_SIMPLEX, 0.35, (255, 255, 255), 1, cv2.LINE_AA)
    return img


def trial_strip(recordings: list[str], labels: list[str], out: str, columns: int = 6) -> Path:
    check_image_out(out)
    rows = []
    for i, path in enumerate(recordings):
        if not Path(path).is_file():
            raise DatasetError(f"{path}: no such file (expected a grasp-trial recording, runs/…/recordings/…/trial-000.mcap)")
        frames = _frames(Path(path))
        if not frames:
            raise DatasetError(
                f"{path}: no camera images: a strip is drawn from grasp-trial recordings (`ec trials grasp`); opening trials record no camera, and a grasp trial with --record-every 0 records nothing"
            )
        picks = np.linspace(0, len(frames) - 1, columns).round().astype(int)
        tiles = []
        for k in picks:
            t, bgr, notes = frames[k]
            tile = _draw(bgr, notes)
            cv2.putText(tile, f"t = {t:.1f} s", (4, tile.shape[0] - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1, cv2.LINE_AA)
            tiles.append(tile)
        row = np.hstack(tiles)
        label = labels[i] if i < len(labels) else Path(path).name
        band = np.full((22, row.shape[1], 3), 30, np.uint8)
        cv2.putText(band, label, (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
        rows.append(np.vstack([band, row]))
    width = max(r.shape[1] for r in rows)
    rows = [np.pad(r, ((0, 0), (0, width - r.shape[1]), (0, 0))) for r in rows]
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(out, np.vstack(rows)):
        raise OSError(f"{out}: cv2 could not write the image")
    return Path(out)


def _caption(tile: np.ndarray, text: str, corner: str = "bottom") -> np.ndarray:
    y = tile.shape[0] - 6 if corner == "bottom" else 14
    cv2.putText(tile, text, (4, y), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1, cv2.LINE_AA)
    return tile


def clip_tiles(recording: str) -> list[np.ndarray]:
    """A trial's clip frames (BGR): with a third-person view recorded (``ec trials … --record-view``),
    one per view, beside the latest wrist frame at that time with its detections; else the wrist
    frames alone."""
    path = Path(recording)
    if not path.is_file():
        raise DatasetError(f"{recording}: no such file (expected a trial recording, runs/…/recordings/…/trial-000.mcap)")
    wrist = _frames(path)
    if not wrist:
        raise DatasetError(f"{recording}: no camera images (grasp and full-task trials record them; opening trials do not)")
    views = _frames(path, "/camera/view")
    if not views:
        return [_caption(_draw(bgr, notes), f"t = {t:.1f} s") for t, bgr, notes in wrist]
    times = np.array([t for t, _, _ in wrist])
    tiles = []
    for t, view, _ in views:
        k = max(int(np.searchsorted(times, t, side="right")) - 1, 0)
        _, bgr, notes = wrist[k]
        left = _caption(_draw(bgr, notes), "wrist camera", "top")
        right = _caption(_caption(view.copy(), f"t = {t:.1f} s"), "scene", "top")
        if right.shape[0] != left.shape[0]:
            right = cv2.resize(right, (int(right.shape[1] * left.shape[0] / right.shape[0]), left.shape[0]))
        tiles.append(np.hstack([left, right]))
    return tiles


def trial_clip(recording: str, out: str, max_frames: int = 80, frame_ms: int = 150) -> Path:
    """A trial as an animated GIF (:func:`clip_tiles`, at most ``max_frames`` spread evenly)."""
    from PIL import Image

    tiles = clip_tiles(recording)
    picks = np.unique(np.linspace(0, len(tiles) - 1, min(max_frames, len(tiles))).round().astype(int))
    images = [Image.fromarray(cv2.cvtColor(tiles[k], cv2.COLOR_BGR2RGB)).quantize(colors=128, dither=Image.Dither.NONE) for k in picks]
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    images[0].save(out, save_all=True, append_images=images[1:], duration=frame_ms, loop=0, optimize=True)
    return Path(out)
