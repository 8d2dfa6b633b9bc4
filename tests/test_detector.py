"""ec_perception.detector: the dataset reader, augmentation, the model, training, loading, evaluation
and the command line, on a tiny dataset MCAP written here to docs/vision-dataset.md."""

import base64
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # before torch loads (DESIGN §6)

import cv2
import numpy as np
import pytest
import torch
from mcap.writer import Writer
from torchvision.ops import MultiScaleRoIAlign

from conftest import ROOT
from ec_perception.detector.augment import Sample, augment, hflip, recolour_part, rotate, scene_jitter, vflip
from ec_perception.detector.dataset import DatasetError, InterruptedDatasetWarning, contact_sheet, export_coco, load_dataset
from ec_perception.detector.evaluate import KEYS, RolledFrame, evaluate, evaluate_frames, format_table, frame_camera_pose, iou, rotation_matrix, yaw_error_deg
from ec_perception.detector.infer import Detection, Detector, ModelFileError
from ec_perception.detector.model import build_model, to_input
from ec_perception.detector.roi_align import SparseRoIAlign
from ec_perception.detector.train import heldout_split, losses_png_path, train
from ec_perception.half_turn import double_angle, from_double_angle, wrap_half_turn
from ec_perception.recording import CutOffWarning

torch.set_num_threads(2)
W, H = 320, 240
SQUARE = (40, 200, 230)  # RGB of the drawn square
MARK = (250, 30, 30)  # RGB of the bar along the finger axis (what makes the yaw visible)
# (centre u, v, side px, yaw rad) per positive; then the negatives.
POSITIVES = [(60 + 20 * i, 70 + 11 * i, 30 + 3 * i, -1.3 + 0.3 * i) for i in range(10)]
NEGATIVES = 2


def square_corners(u: float, v: float, side: float, yaw: float) -> np.ndarray:
    """The square's corners: edges along the finger axis (cos ψ, sin ψ) and across it."""
    a = np.array([math.cos(yaw), math.sin(yaw)]) * side / 2
    b = np.array([-math.sin(yaw), math.cos(yaw)]) * side / 2
    c = np.array([u, v])
    return np.array([c + a + b, c - a + b, c - a - b, c + a - b])


def bar_corners(u: float, v: float, side: float, yaw: float) -> np.ndarray:
    """A bar 0.8 side long along the finger axis and 0.25 side wide: the yaw, modulo 180°, is visible."""
    a = np.array([math.cos(yaw), math.sin(yaw)]) * 0.4 * side
    b = np.array([-math.sin(yaw), math.cos(yaw)]) * 0.125 * side
    c = np.array([u, v])
    return np.array([c + a + b, c - a + b, c - a - b, c + a - b])


def square_pixel(k: int) -> tuple[int, int]:
    """(row, column) of a pixel of positive ``k``'s square beside the bar."""
    u, v, side, yaw = POSITIVES[k]
    return round(v + 0.3 * side * math.cos(yaw)), round(u - 0.3 * side * math.sin(yaw))


def render(u: float, v: float, side: float, yaw: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """RGB uint8 and depth mm uint16: a textured background, the square, a bar along the finger axis."""
    rng = np.random.default_rng(seed)
    rgb = np.clip(rng.normal(110, 12, (H, W, 3)), 0, 255).astype(np.uint8)
    depth = np.full((H, W), 600, np.uint16)
    corners = square_corners(u, v, side, yaw)
    cv2.fillPoly(rgb, [np.round(corners).astype(np.int32)], SQUARE)
    cv2.fillPoly(depth, [np.round(corners).astype(np.int32)], 400)
    cv2.fillPoly(rgb, [np.round(bar_corners(u, v, side, yaw)).astype(np.int32)], MARK)
    return rgb, depth


def png(img: np.ndarray) -> str:
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_RGB2BGR)
    ok, data = cv2.imencode(".png", img)
    assert ok
    return base64.b64encode(data.tobytes()).decode()


def dataset_meta(n: int, **extra) -> dict:
    meta = {
        "format": "ec-vision-dataset/1",
        "kind": "augmented",
        "demo": "demo.mcap",
        "scene": "knob",
        "scene_seed": "1",
        "width": str(W),
        "height": str(H),
        "fx": "300",
        "fy": "300",
        "cx": "160",
        "cy": "120",
    }
    meta.update(depth_scale="0.001", grasp_width="0.03", grasp_pose="[0.5, 0, 0.3, 1, 0, 0, 0]", grasp_below_surface="0.01", images=str(n), positives=str(len(POSITIVES)), seed="7")
    meta.update(extra)
    return meta


def write_dataset(path, *, labels: bool = True, odd_size_frame: int | None = None, drop_topic: tuple[int, str] | None = None, metadata: bool = True, provisional: bool = False) -> list[dict]:
    """A dataset MCAP as `ec augment vision` writes it (docs/vision-dataset.md); returns the labels.
    `provisional`: the metadata first, marked interrupted, as the writer does before the frames."""
    written = []
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        if provisional:
            w.add_metadata("dataset", dataset_meta(len(POSITIVES) + NEGATIVES, interrupted="true"))
        schema = {}
        for name in ("foxglove.CompressedImage", "foxglove.CameraCalibration", "foxglove.ImageAnnotations", "foxglove.PoseInFrame", "ec.GraspLabel"):
            schema[name] = w.register_schema(name, "jsonschema", b'{"type":"object"}')
        ch = {
            "/camera/image": w.register_channel("/camera/image", "json", schema["foxglove.CompressedImage"]),
            "/camera/depth": w.register_channel("/camera/depth", "json", schema["foxglove.CompressedImage"]),
            "/camera/calibration": w.register_channel("/camera/calibration", "json", schema["foxglove.CameraCalibration"]),
            "/camera/annotations": w.register_channel("/camera/annotations", "json", schema["foxglove.ImageAnnotations"]),
            "/camera/pose": w.register_channel("/camera/pose", "json", schema["foxglove.PoseInFrame"]),
            "/dataset/label": w.register_channel("/dataset/label", "json", schema["ec.GraspLabel"]),
        }
        calib = {"timestamp": {"sec": 0, "nsec": 0}, "frame_id": "camera", "width": W, "height": H, "K": [300, 0, 160, 0, 300, 120, 0, 0, 1]}
        w.add_message(ch["/camera/calibration"], 0, json.dumps(calib).encode(), 0)
        n = len(POSITIVES) + NEGATIVES
        for k in range(n):
            t = (k + 1) * 100_000_000
            stamp = {"sec": t // 10**9, "nsec": t % 10**9}
            if k < len(POSITIVES):
                u, v, side, yaw = POSITIVES[k]
                rgb, depth = render(u, v, side, yaw, k)
                c = square_corners(u, v, side, yaw)
                label = {
                    "timestamp": stamp,
                    "index": k,
                    "visible": True,
                    "reason": "visible",
                    "box": [*c.min(0).tolist(), *c.max(0).tolist()],
                    "center": [u, v],
                    "yaw": wrap_half_turn(yaw),
                    "depth": 0.4,
                    "corners": c.tolist(),
                }
            else:
                rng = np.random.default_rng(k)
                rgb = np.clip(rng.normal(110, 12, (H, W, 3)), 0, 255).astype(np.uint8)
                depth = np.full((H, W), 600, np.uint16)
                label = {"timestamp": stamp, "index": k, "visible": False, "reason": "out_of_view" if k % 2 else "occluded", "box": None, "center": [0, 0], "yaw": 0.0, "depth": 0.4, "corners": []}
            if k == odd_size_frame:
                rgb = cv2.resize(rgb, (160, 120))
            messages = {
                "/camera/image": {"timestamp": stamp, "frame_id": "camera", "format": "png", "data": png(rgb)},
                "/camera/depth": {"timestamp": stamp, "frame_id": "camera", "format": "png", "data": png(depth)},
                "/camera/annotations": {"circles": [], "points": [], "texts": []},
                "/camera/pose": {"timestamp": stamp, "frame_id": "panda_link0", "pose": {"position": {"x": 0, "y": 0, "z": 0.5}, "orientation": {"x": 0, "y": 0, "z": 0, "w": 1}}},
                "/dataset/label": label,
            }
            for topic, body in messages.items():
                if topic == "/dataset/label" and not labels:
                    continue
                if drop_topic == (k, topic):
                    continue
                w.add_message(ch[topic], t, json.dumps(body).encode(), t)
            written.append(label)
        if metadata:
            w.add_metadata("dataset", dataset_meta(n))
        w.finish()
    return written


@pytest.fixture(scope="module")
def dataset_path(tmp_path_factory):
    path = tmp_path_factory.mktemp("ds") / "tiny.mcap"
    write_dataset(path)
    return path


@pytest.fixture(scope="module")
def trained(dataset_path, tmp_path_factory):
    """A 3-iteration fast model (the weights are untrained; the file and its plumbing are real)."""
    out = tmp_path_factory.mktemp("model") / "fast.pt"
    meta = train(dataset_path, "fast", out, minutes=5, iterations=3, seed=1, progress=False)
    return out, meta


def test_an_iteration_budget_gives_the_same_model_twice(dataset_path, trained, tmp_path):
    """With an iteration budget the schedule follows the iterations alone and torch runs its
    deterministic algorithms: the same seed and budget give the same weights, byte for byte."""
    first, meta = trained
    again = tmp_path / "again.pt"
    train(dataset_path, "fast", again, minutes=5, iterations=3, seed=1, progress=False)
    a, b = torch.load(first, weights_only=True), torch.load(again, weights_only=True)
    assert a["state_dict"].keys() == b["state_dict"].keys()
    for k in a["state_dict"]:
        assert torch.equal(a["state_dict"][k], b["state_dict"][k]), k
    assert meta["training"]["budget"] == "iterations" and not meta["training"].get("capped_by_minutes")
    other = tmp_path / "other.pt"
    train(dataset_path, "fast", other, minutes=5, iterations=3, seed=2, progress=False)
    c = torch.load(other, weights_only=True)
    assert any(not torch.equal(a["state_dict"][k], c["state_dict"][k]) for k in a["state_dict"]), "another seed, another model"


# --- dataset -------------------------------------------------------------------------------------


def test_the_reader_returns_the_frames_images_and_labels(dataset_path):
    ds = load_dataset(dataset_path)
    assert len(ds) == len(POSITIVES) + NEGATIVES and ds.positives == len(POSITIVES)
    assert (ds.width, ds.height, ds.depth_scale) == (W, H, 0.001) and ds.metadata["grasp_width"] == "0.03"
    assert ds.calibration["width"] == W and [f.index for f in ds.frames] == list(range(len(ds)))
    f = ds.frames[3]
    u, v, side, yaw = POSITIVES[3]
    assert f.visible and f.yaw == pytest.approx(wrap_half_turn(yaw)) and f.label["center"] == [u, v]
    rgb, depth = f.rgb, f.depth
    assert rgb.shape == (H, W, 3) and rgb.dtype == np.uint8 and depth.dtype == np.float32
    assert tuple(rgb[square_pixel(3)]) == SQUARE and tuple(rgb[round(v), round(u)]) == MARK  # RGB order, not BGR
    assert depth[round(v), round(u)] == pytest.approx(0.4) and depth[2, 2] == pytest.approx(0.6)
    neg = ds.frames[-1]
    assert not neg.visible and neg.box is None and neg.label["reason"] in ("occluded", "out_of_view")


def test_a_dataset_without_labels_is_refused(tmp_path):
    path = tmp_path / "nolabels.mcap"
    write_dataset(path, labels=False)
    with pytest.raises(DatasetError, match="without labels") as e:
        load_dataset(path)
    assert str(path) in str(e.value) and "\n" not in str(e.value)


def test_an_image_of_another_size_is_refused_naming_both_sizes(tmp_path):
    path = tmp_path / "odd.mcap"
    write_dataset(path, odd_size_frame=4)
    with pytest.raises(DatasetError, match="another size") as e:
        load_dataset(path)
    assert "frame 4" in str(e.value) and "160x120" in str(e.value) and "320x240" in str(e.value)


def test_other_broken_datasets_get_one_line_reasons(dataset_path, tmp_path):
    missing = tmp_path / "missing.mcap"
    write_dataset(missing, drop_topic=(2, "/camera/depth"))
    with pytest.raises(DatasetError, match=r"frame 2 .*no /camera/depth"):
        load_dataset(missing)
    nometa = tmp_path / "nometa.mcap"
    write_dataset(nometa, metadata=False)
    with pytest.raises(DatasetError, match="no 'dataset' metadata"):
        load_dataset(nometa)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(dataset_path.read_bytes()[: dataset_path.stat().st_size * 2 // 3])
    with pytest.warns(CutOffWarning), pytest.raises(DatasetError, match="cut off before its 'dataset' metadata"):
        load_dataset(cut)
    text = tmp_path / "notes.mcap"
    text.write_text("not a recording\n")
    with pytest.raises(DatasetError, match="not an MCAP"):
        load_dataset(text)
    with pytest.raises(DatasetError, match="no such file"):
        load_dataset(tmp_path / "absent.mcap")


def test_a_dataset_cut_off_by_kill_9_is_recovered_with_a_warning(tmp_path):
    # As `ec augment vision` leaves it when killed: provisional metadata first, frames, no end.
    whole = tmp_path / "whole.mcap"
    write_dataset(whole, metadata=False, provisional=True)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(whole.read_bytes()[: whole.stat().st_size * 2 // 3])
    with pytest.warns(InterruptedDatasetWarning, match="cut off"):
        ds = load_dataset(cut)
    assert 0 < len(ds) < len(POSITIVES) + NEGATIVES and not ds.complete
    for command in (("show", str(cut), "--out", str(tmp_path / "sheet.png")), ("export", str(cut), "--coco", str(tmp_path / "coco"))):
        r = _cli(*command)
        assert r.returncode == 0, r.stderr
        assert "cut off" in r.stderr and "Traceback" not in r.stderr


def test_export_coco_and_the_contact_sheet(dataset_path, tmp_path):
    ds = load_dataset(dataset_path)
    coco = json.loads(export_coco(ds, tmp_path / "coco").read_text())
    assert len(coco["images"]) == len(ds) and len(coco["annotations"]) == len(POSITIVES)
    assert coco["categories"] == [{"id": 1, "name": "grasp", "supercategory": "grasp"}]
    a = coco["annotations"][3]
    x1, y1, x2, y2 = ds.frames[3].box
    assert a["bbox"] == pytest.approx([x1, y1, x2 - x1, y2 - y1]) and a["yaw"] == pytest.approx(ds.frames[3].yaw) and a["visible"] is True
    annotated = {a["image_id"] for a in coco["annotations"]}
    negatives = [im for im in coco["images"] if im["id"] not in annotated]
    assert len(negatives) == NEGATIVES
    img = cv2.imread(str(tmp_path / "coco" / coco["images"][3]["file_name"]))
    assert img.shape == (H, W, 3) and tuple(img[square_pixel(3)][::-1]) == SQUARE
    sheet = cv2.imread(str(contact_sheet(ds, tmp_path / "sheet.png", columns=4, rows=2)))
    assert sheet.shape == (2 * (H + 2) + 2, 4 * (W + 2) + 2, 3)


# --- augmentation --------------------------------------------------------------------------------


def _pixel_geometry(rgb: np.ndarray) -> tuple[tuple[float, float, float, float], float]:
    """The square's box and the finger axis' angle (the bar's principal axis), from pixels alone."""
    mark = np.all(np.abs(rgb.astype(int) - MARK) < 3, axis=2)
    square = np.all(np.abs(rgb.astype(int) - SQUARE) < 3, axis=2) | mark
    ys, xs = np.nonzero(square)
    m = cv2.moments(mark.astype(np.uint8), binaryImage=True)
    angle = from_double_angle(m["mu20"] - m["mu02"], 2 * m["mu11"])
    return (xs.min(), ys.min(), xs.max() + 1, ys.max() + 1), wrap_half_turn(angle)


@pytest.mark.parametrize("flip", ["h", "v", "hv"])
def test_flips_move_the_box_and_keep_the_yaw_consistent_with_the_pixels(dataset_path, flip):
    f = load_dataset(dataset_path).frames[6]
    s = Sample(f.rgb, f.depth, f.box, f.yaw)
    box0, yaw0 = _pixel_geometry(s.rgb)
    assert yaw_error_deg(yaw0, s.yaw) < 6 and iou(box0, s.box) > 0.85  # the recomputation works
    for axis in flip:
        s = hflip(s) if axis == "h" else vflip(s)
    box, yaw = _pixel_geometry(np.ascontiguousarray(s.rgb))
    assert iou(box, s.box) > 0.85, (box, s.box)
    assert yaw_error_deg(yaw, s.yaw) < 6, (math.degrees(yaw), math.degrees(s.yaw))
    assert -math.pi / 2 < s.yaw <= math.pi / 2
    assert s.depth[round((s.box[1] + s.box[3]) / 2), round((s.box[0] + s.box[2]) / 2)] == pytest.approx(0.4)


@pytest.mark.parametrize("angle", [0.4, -1.1, 2.6, math.pi / 2])
def test_rotation_turns_the_yaw_and_the_box_with_the_pixels(dataset_path, angle):
    # A camera roll about the optical axis: the finger axis seen in the image turns by the same angle.
    frames = load_dataset(dataset_path).frames
    f = frames[6]
    corners = np.asarray(f.label["corners"], float)
    s = Sample(f.rgb, f.depth, f.box, f.yaw, corners)
    r = rotate(s, angle, (160.0, 120.0))
    assert r.box is not None
    box, yaw = _pixel_geometry(np.ascontiguousarray(r.rgb))
    assert iou(box, r.box) > 0.85, (box, r.box)
    assert yaw_error_deg(yaw, r.yaw) < 6, (math.degrees(yaw), math.degrees(r.yaw))
    assert yaw_error_deg(r.yaw, s.yaw + angle) < 1e-6
    assert r.depth[round((r.box[1] + r.box[3]) / 2), round((r.box[0] + r.box[2]) / 2)] == pytest.approx(0.4)
    # A square turned out of the image is a negative, as the labels define.
    far = frames[9]
    out = rotate(Sample(far.rgb, far.depth, far.box, far.yaw, np.asarray(far.label["corners"], float)), math.pi, (20.0, 20.0))
    assert out.box is None and out.yaw is None


def test_a_rolled_evaluation_frame_turns_its_pixels_label_and_camera_together(dataset_path):
    f = load_dataset(dataset_path).frames[5]
    angle = math.radians(35)
    r = RolledFrame(f, angle, (160.0, 120.0))
    box, yaw = _pixel_geometry(np.ascontiguousarray(r.rgb))
    assert r.visible and iou(box, r.box) > 0.85 and yaw_error_deg(yaw, r.label["yaw"]) < 6
    # The camera turned by −35° about its optical axis: a camera-frame direction d is seen rolled.
    before, after = rotation_matrix(frame_camera_pose(f)), rotation_matrix(frame_camera_pose(r))
    d = np.array([math.cos(f.yaw), math.sin(f.yaw), 0.0])
    seen = after.T @ before @ d
    assert yaw_error_deg(math.atan2(seen[1], seen[0]), r.label["yaw"]) < 1e-6
    u, v = f.label["center"]
    ru, rv = r.label["center"]
    assert math.hypot(ru - 160, rv - 120) == pytest.approx(math.hypot(u - 160, v - 120))


def test_the_part_in_the_box_gets_another_colour_and_the_far_table_keeps_its_own(dataset_path):
    f = load_dataset(dataset_path).frames[3]
    s = Sample(f.rgb, f.depth, f.box, f.yaw)
    row, col = square_pixel(3)
    x1, y1, x2, y2 = f.box
    colours = set()
    for seed in range(8):
        a = recolour_part(s, np.random.default_rng(seed))
        assert np.array_equal(a.rgb, recolour_part(s, np.random.default_rng(seed)).rgb)
        colours.add(tuple(int(c) // 16 for c in a.rgb[row, col]))
        assert np.array_equal(a.depth, s.depth) and a.box == s.box and a.yaw == s.yaw
        # Far from the box (beyond the 4-box window) nothing changes.
        w = x2 - x1
        far = np.ones(s.rgb.shape[:2], bool)
        far[max(0, int(y1 - 3 * w)) : int(y2 + 3 * w), max(0, int(x1 - 3 * w)) : int(x2 + 3 * w)] = False
        assert np.array_equal(a.rgb[far], s.rgb[far])
    assert len(colours) >= 6, colours


def test_scene_jitter_paints_around_the_box_and_is_seeded():
    # A uniform frame: whatever is pasted, erased or blended must stay off the labelled box.
    rgb = np.full((H, W, 3), (90, 120, 150), np.uint8)
    depth = np.full((H, W), 0.5, np.float32)
    box = (140.0, 100.0, 180.0, 140.0)
    s = Sample(rgb, depth, box, 0.3)
    changed = 0
    for seed in range(20):
        a = scene_jitter(s, np.random.default_rng(seed))
        b = scene_jitter(s, np.random.default_rng(seed))
        assert np.array_equal(a.rgb, b.rgb) and np.array_equal(a.depth, b.depth)
        assert a.box == s.box and a.yaw == s.yaw
        inside = a.rgb[100:140, 140:180].reshape(-1, 3)
        assert (inside == inside[0]).all(), f"seed {seed}: the box was painted over"
        d = a.depth[100:140, 140:180]
        assert ((np.abs(d - 0.5) < 0.01) | (d == 0)).all(), f"seed {seed}: the box's depth was changed"
        outside = a.depth[a.depth > 0]
        assert (np.abs(outside - 0.5) < 0.01).all(), f"seed {seed}: pasted blobs are flat: only noise in depth"
        changed += int(not np.array_equal(a.rgb, s.rgb))
    assert changed >= 15


def test_augment_is_seeded_and_photometric_can_be_off(dataset_path):
    f = load_dataset(dataset_path).frames[2]
    s = Sample(f.rgb, f.depth, f.box, f.yaw)
    a = augment(s, np.random.default_rng(5), "colour")
    b = augment(s, np.random.default_rng(5), "colour")
    assert np.array_equal(a.rgb, b.rgb) and a.box == b.box and a.rgb.flags.c_contiguous
    changed = [not np.array_equal(augment(s, np.random.default_rng(i), "colour", flips=False).rgb, s.rgb) for i in range(6)]
    assert any(changed)
    for i in range(6):
        plain = augment(s, np.random.default_rng(i), "none")
        flipped = s
        rng = np.random.default_rng(i)
        if rng.random() < 0.5:
            flipped = hflip(flipped)
        if rng.random() < 0.5:
            flipped = vflip(flipped)
        assert np.array_equal(plain.rgb, flipped.rgb) and plain.yaw == flipped.yaw
    with pytest.raises(ValueError, match="photometric"):
        augment(s, np.random.default_rng(0), "texture")


# --- model ---------------------------------------------------------------------------------------


def _batch(ds, idx, input="rgb"):
    frames = [ds.frames[i] for i in idx]
    images = [to_input(f.rgb, f.depth, input) for f in frames]
    targets = []
    for f in frames:
        if f.visible:
            targets.append({"boxes": torch.tensor([f.box]), "labels": torch.tensor([1]), "yaw": torch.tensor([f.yaw])})
        else:
            targets.append({"boxes": torch.zeros((0, 4)), "labels": torch.zeros((0,), dtype=torch.int64), "yaw": torch.zeros((0,))})
    return images, targets


@pytest.mark.parametrize("input", ["rgb", "rgbd", "rgbd-relief"])
def test_the_fast_model_trains_with_a_yaw_loss(dataset_path, input):
    torch.manual_seed(0)
    ds = load_dataset(dataset_path)
    model = build_model("fast", input).train()
    images, targets = _batch(ds, [0, 5, len(ds) - 1], input)
    assert images[0].shape == ({"rgb": 3, "rgbd": 4, "rgbd-relief": 5}[input], H, W)
    losses = model(images, targets)
    assert set(losses) == {"loss_objectness", "loss_rpn_box_reg", "loss_classifier", "loss_box_reg", "loss_yaw"}
    assert all(torch.isfinite(v) for v in losses.values()) and losses["loss_yaw"] > 0
    sum(losses.values()).backward()
    grad = model.roi_heads.yaw_head[0].weight.grad
    assert grad is not None and grad.abs().sum() > 0
    assert model.backbone[0][0].weight.grad.abs().sum() > 0


def test_a_batch_of_negatives_has_a_zero_yaw_loss(dataset_path):
    ds = load_dataset(dataset_path)
    model = build_model("fast").train()
    losses = model(*_batch(ds, [len(ds) - 1, len(ds) - 2]))
    assert losses["loss_yaw"] == 0 and torch.isfinite(sum(losses.values()))


def test_sparse_roi_align_gives_torchvision_numbers_and_gradients():
    torch.manual_seed(0)
    feat = torch.randn(3, 8, 15, 20, requires_grad=True)
    boxes = [
        torch.tensor([[0.0, 0, 320, 240], [-30, -30, 5, 5], [300, 200, 400, 300], [10, 10, 10.5, 10.2], [100.3, 50.7, 180.1, 120.9]]),
        torch.zeros((0, 4)),
        torch.rand(9, 2).mul(300).repeat(1, 2) + torch.tensor([0, 0, 20, 30.0]),
    ]
    ours = SparseRoIAlign(["0"], 7, 2)({"0": feat}, boxes, [(240, 320)] * 3)
    theirs = MultiScaleRoIAlign(["0"], 7, 2)({"0": feat}, boxes, [(240, 320)] * 3)
    assert ours.shape == theirs.shape == (14, 8, 7, 7) and torch.allclose(ours, theirs, atol=1e-5)
    g = torch.randn_like(theirs)
    (g_ours,) = torch.autograd.grad((ours * g).sum(), feat)
    (g_theirs,) = torch.autograd.grad((theirs * g).sum(), feat)
    assert torch.allclose(g_ours, g_theirs, atol=1e-4)
    assert isinstance(build_model("fast").roi_heads.box_roi_pool, SparseRoIAlign)


def test_r50fpn_runs_at_native_size_with_unit_yaw_vectors(dataset_path):
    ds = load_dataset(dataset_path)
    model = build_model("r50fpn").eval()
    with torch.inference_mode():
        out = model([to_input(ds.frames[0].rgb, None, "rgb")])[0]
    assert set(out) >= {"boxes", "scores", "labels", "yaw_cs"} and out["yaw_cs"].shape == (len(out["boxes"]), 2)
    if len(out["boxes"]):
        assert torch.allclose(out["yaw_cs"].norm(dim=1), torch.ones(len(out["boxes"])), atol=1e-4)
    assert (model.transform.min_size, model.transform.max_size) == ((240,), 320)
    with pytest.raises(ValueError, match="unknown detector config"):
        build_model("resnet18")


# --- training, the model file, inference ---------------------------------------------------------


def test_heldout_blocks_are_contiguous_and_disjoint():
    train_idx, held = heldout_split(1000, seed=3)
    assert len(held) == 100 and not set(train_idx) & set(held) and sorted(train_idx + held) == list(range(1000))
    runs = np.split(np.array(held), np.nonzero(np.diff(held) != 1)[0] + 1)
    assert all(len(r) >= 20 for r in runs)
    assert heldout_split(1000, seed=3) == (train_idx, held) and heldout_split(1000, seed=4) != (train_idx, held)
    assert heldout_split(1) == ([0], [])


def test_a_short_training_run_writes_a_plain_weights_model(trained, dataset_path):
    out, meta = trained
    data = torch.load(out, map_location="cpu", weights_only=True)
    assert data["format"] == "ec-grasp-detector/1" and data["config"] == "fast" and data["input"] == "rgb" and data["image_size"] == [240, 320]
    assert data["meta"]["grasp_below_surface"] == "0.01" and data["meta"]["training"]["iterations"] == 3
    assert data["meta"]["training"]["status"] == "done" and set(data["meta"]["training"]["final_losses"]) >= {"loss_yaw", "total"}
    held = data["meta"]["heldout"]
    assert held is not None and set(KEYS) <= set(held) and held["frames"] == data["meta"]["training"]["heldout_frames"] >= 1
    assert losses_png_path(out).exists() and cv2.imread(str(losses_png_path(out))) is not None
    assert not list(out.parent.glob("*.partial*"))

    det = Detector.load(out, expect_config="fast")
    assert det.config == "fast" and det.meta["training"]["iterations"] == 3 and not det.model.training
    f = load_dataset(dataset_path).frames[0]
    rgb = np.frombuffer(f.rgb.tobytes(), np.uint8).reshape(H, W, 3)  # read-only, like the sidecar's frame
    found = det.detect(rgb, f.depth)
    assert isinstance(found, list) and all(isinstance(d, Detection) for d in found)
    assert [d.score for d in found] == sorted((d.score for d in found), reverse=True)
    for d in found:
        assert len(d.box) == 4 and 0 <= d.score <= 1 and math.hypot(d.cos2, d.sin2) == pytest.approx(1, abs=1e-3)
        assert -math.pi / 2 < d.yaw <= math.pi / 2 and double_angle(d.yaw) == pytest.approx((d.cos2, d.sin2), abs=1e-3)
    det.model.roi_heads.score_thresh = 1.01  # nothing can pass: "nothing detected" is an answer, not an error
    assert det.detect(f.rgb, f.depth) == []


def test_the_detection_yaw_is_half_the_double_angle():
    d = Detection((0, 0, 10, 10), 0.9, *double_angle(1.2))
    assert d.yaw == pytest.approx(wrap_half_turn(1.2)) and d.center == (5, 5)
    assert Detection((0, 0, 1, 1), 1, math.cos(-3.0), math.sin(-3.0)).yaw == pytest.approx(-1.5)


def test_load_refuses_another_config_naming_both(trained):
    with pytest.raises(ModelFileError, match="model is config 'fast', expected 'r50fpn'"):
        Detector.load(trained[0], expect_config="r50fpn")


def test_load_refuses_corrupt_foreign_and_code_files(trained, tmp_path):
    data = trained[0].read_bytes()
    cut = tmp_path / "cut.pt"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(ModelFileError, match="corrupt or truncated"):
        Detector.load(cut)
    junk = tmp_path / "junk.pt"
    junk.write_text("hello\n")
    with pytest.raises(ModelFileError, match="not a model file"):
        Detector.load(junk)
    # Random bytes whose first opcodes read as a call (REDUCE) before they stop being a pickle.
    noise = tmp_path / "noise.pt"
    noise.write_bytes(np.random.default_rng(21).bytes(4096))
    with pytest.raises(ModelFileError, match="not a model file"):
        Detector.load(noise)
    empty = tmp_path / "empty.pt"
    empty.write_bytes(b"")
    with pytest.raises(ModelFileError, match="not a model file"):
        Detector.load(empty)
    code = tmp_path / "code.pt"
    torch.save(Sample(np.zeros((1, 1, 3), np.uint8), np.zeros((1, 1), np.float32), None, None), code)
    with pytest.raises(ModelFileError, match="refused: the file would need unpickling of code; only plain weights files are loaded"):
        Detector.load(code)
    foreign = tmp_path / "foreign.pt"
    torch.save({"state_dict": {}}, foreign)
    with pytest.raises(ModelFileError, match="not a model file of ours"):
        Detector.load(foreign)
    with pytest.raises(ModelFileError, match="no such file"):
        Detector.load(tmp_path / "absent.pt")


def test_load_refuses_weights_that_do_not_fit_the_config(trained, tmp_path):
    data = torch.load(trained[0], map_location="cpu", weights_only=True)
    data["input"] = "rgbd"  # a 4-channel first conv, but the file holds the 3-channel one
    wrong = tmp_path / "wrong.pt"
    torch.save(data, wrong)
    with pytest.raises(ModelFileError, match="do not fit config 'fast' \\(input 'rgbd'\\).*size mismatch"):
        Detector.load(wrong)
    del data["state_dict"]["roi_heads.yaw_head.0.weight"]
    data["input"] = "rgb"
    torch.save(data, wrong)
    with pytest.raises(ModelFileError, match="1 missing"):
        Detector.load(wrong)


def test_evaluate_returns_the_documented_metrics(trained, dataset_path):
    r = evaluate(trained[0], dataset_path, score_threshold=0.0)
    assert set(KEYS) <= set(r) and json.loads(json.dumps(r)) == r
    assert (r["frames"], r["positives"], r["negatives"]) == (len(POSITIVES) + NEGATIVES, len(POSITIVES), NEGATIVES)
    assert r["recall"] == r["matched"] / r["positives"] and r["false_positive_rate"] == r["false_positives"] / r["negatives"]
    assert r["inference_ms_median"] > 0 and r["inference_ms_mean"] > 0
    for k in ("center_error_px", "yaw_error_deg"):
        if r["matched"]:
            assert 0 <= r[f"{k}_median"] <= r[f"{k}_p90"]
        else:
            assert r[f"{k}_median"] is None
    strict = evaluate(trained[0], dataset_path, score_threshold=1.0)
    assert strict["false_positives"] == 0 and strict["matched"] == 0


class KnownDetector:
    """Answers each frame of the tiny dataset, in order, with a planned top box: the label's box
    with its yaw turned by a known angle, a box below the threshold, a box beside the label, or
    nothing."""

    def __init__(self, answers: list[Detection | None]):
        self.answers = iter(answers)

    def detect(self, rgb, depth) -> list[Detection]:
        found = next(self.answers)
        return [] if found is None else [found]


def test_evaluation_scores_the_top_box_at_iou_half_and_the_yaw_modulo_180(dataset_path):
    """README: recall is the top box at IoU ≥ 0.5 (at or above the score threshold) on positives;
    yaw errors are modulo 180° on matched boxes; a negative with a top box is a false positive."""
    frames = load_dataset(dataset_path).frames

    def label(f, turn_deg: float = 0.0, score: float = 0.9, shift: float = 0.0) -> Detection:
        x1, y1, x2, y2 = f.box
        return Detection((x1 + shift, y1, x2 + shift, y2), score, *double_angle(f.yaw + math.radians(turn_deg)))

    positives = frames[: len(POSITIVES)]  # then the NEGATIVES
    answers = [label(f, turn_deg=170) for f in positives[:7]]  # 170° off = 10° modulo 180°
    answers.append(label(positives[7], score=0.4))  # below the threshold: a miss
    answers.append(label(positives[8], shift=positives[8].box[2] - positives[8].box[0]))  # beside it: IoU 0
    answers.append(label(positives[9], turn_deg=-95))  # 85° off
    answers += [label(positives[0], score=0.6), None]  # a false positive, then "nothing detected"
    r = evaluate_frames(KnownDetector(answers), frames, score_threshold=0.5)
    assert (r["positives"], r["matched"], r["negatives"], r["false_positives"]) == (10, 8, 2, 1)
    assert r["recall"] == 0.8 and r["false_positive_rate"] == 0.5
    assert r["yaw_error_deg_median"] == pytest.approx(10.0) and r["yaw_error_deg_p90"] == pytest.approx(10 + 0.3 * 75)  # 7 × 10°, 1 × 85°
    assert r["center_error_px_p90"] == pytest.approx(0.0, abs=1e-9)


# --- command line --------------------------------------------------------------------------------


def _cli(*args: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(ROOT / "py" / "perception"))
    return subprocess.run([sys.executable, "-m", "ec_perception.detector", *args], capture_output=True, text=True, env=env, timeout=120)


def test_cli_mistakes_are_one_line_exit_2_and_bad_files_exit_1(dataset_path, tmp_path):
    r = _cli("train", "--dataset", str(dataset_path), "--config", "fast", "--out", str(tmp_path / "m.pt"), "--minutes", "0")
    assert r.returncode == 2 and r.stderr.startswith("error: ") and len(r.stderr.strip().splitlines()) == 1 and "--minutes" in r.stderr
    r = _cli("eval", "--model", str(tmp_path / "absent.pt"), "--dataset", str(dataset_path))
    assert r.returncode == 1 and r.stderr.strip().splitlines() == [f"error: {tmp_path / 'absent.pt'}: no such file"]
    r = _cli("show", str(tmp_path / "absent.mcap"), "--out", str(tmp_path / "s.png"))
    assert r.returncode == 1 and len(r.stderr.strip().splitlines()) == 1 and "no such file" in r.stderr
    garbage = tmp_path / "garbage.mcap"
    garbage.write_bytes(b"not a recording")
    r = _cli("export", str(garbage), "--coco", str(tmp_path / "coco"))
    assert r.returncode == 1 and len(r.stderr.strip().splitlines()) == 1 and "garbage.mcap" in r.stderr
    evil = tmp_path / "evil.pt"
    evil.write_bytes(b"cos\nsystem\n(S'echo owned'\ntR.")
    r = _cli("check", "--model", str(evil))
    assert r.returncode == 1 and r.stderr.strip().splitlines() == [f"error: {evil}: refused: the file would need unpickling of code; only plain weights files are loaded"]
    r = _cli("train", "--help")
    assert r.returncode == 0 and "examples:" in r.stdout and "--photometric" in r.stdout


def test_image_outputs_and_strip_inputs_get_one_line_errors(dataset_path, tmp_path):
    def one_line(r, *needles):
        lines = r.stderr.strip().splitlines()
        assert r.returncode == 1 and len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
        for needle in needles:
            assert needle in lines[0], r.stderr

    one_line(_cli("show", str(dataset_path), "--out", str(tmp_path)), "is a directory")
    one_line(_cli("show", str(dataset_path), "--out", str(tmp_path / "x.txt")), ".png", "'.txt'")
    one_line(_cli("strip", str(tmp_path / "absent.mcap"), "--out", str(tmp_path / "s.png")), "absent.mcap", "no such file")
    # A recording without camera images, as an opening trial leaves.
    opening = tmp_path / "opening.mcap"
    with open(opening, "wb") as f:
        w = Writer(f)
        w.start()
        channel = w.register_channel("/trial/step", "json", w.register_schema("ec.Step", "jsonschema", b"{}"))
        w.add_message(channel, 0, b'{"phase": "step"}', 0)
        w.finish()
    one_line(_cli("strip", str(opening), "--out", str(tmp_path / "s.png")), "opening.mcap", "opening trials record no camera")
    assert not (tmp_path / "s.png").exists()


def test_cli_eval_prints_json_or_a_table(trained, dataset_path):
    r = _cli("eval", "--model", str(trained[0]), "--dataset", str(dataset_path), "--json")
    assert r.returncode == 0, r.stderr
    result = json.loads(r.stdout)
    assert set(KEYS) <= set(result) and result["config"] == "fast"
    table = format_table(result)  # what eval prints without --json
    assert "recall @ IoU 0.5" in table and "false positives" in table and f"{result['frames']} frames" in table


def test_ctrl_c_during_training_leaves_a_usable_model(dataset_path, tmp_path):
    out = tmp_path / "interrupted.pt"
    env = dict(os.environ, PYTHONPATH=str(ROOT / "py" / "perception"))
    cmd = [sys.executable, "-m", "ec_perception.detector", "train", "--dataset", str(dataset_path), "--config", "fast", "--out", str(out), "--minutes", "5", "--batch", "2"]
    # stdout is not read: to /dev/null, so a full pipe cannot block the trainer.
    # SIGINT back to its default in the child: a test run started in the background (`./test.sh &`)
    # inherits it ignored, and Python then never raises KeyboardInterrupt.
    p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    err = bytearray()

    def read() -> None:
        while chunk := os.read(p.stderr.fileno(), 4096):
            err.extend(chunk)

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    try:
        deadline = time.monotonic() + 60
        while b"loss" not in err and p.poll() is None and time.monotonic() < deadline:  # the first iteration is done
            time.sleep(0.2)
        p.send_signal(signal.SIGINT)
        assert p.wait(timeout=60) == 130, err.decode(errors="replace")[-2000:]
    finally:
        if p.poll() is None:  # a trainer left running would slow every later test
            p.kill()
            p.wait()
    reader.join(timeout=5)
    assert b"interrupted after" in err and str(out).encode() in err
    det = Detector.load(out)
    assert det.meta["training"]["status"] == "interrupted" and det.meta["training"]["iterations"] >= 1 and det.meta["heldout"] is None
