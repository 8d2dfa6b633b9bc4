"""Training a detector from scratch on CPU within a time budget (DESIGN §6).

The budget is wall-clock time, so the schedule is too: AdamW, a linear warm-up over the first 100
iterations, then a cosine decay over the *fraction of the budget spent* (or of ``iterations``, when
that cap comes first). A held-out split of contiguous blocks (neighbouring funnel frames are
near-duplicates, so a random frame split would measure memory, not generalisation) gives the
metrics stored in the model's ``meta``. The model file (docs/vision-dataset.md) is written
atomically at least every 2 minutes and on Ctrl-C, so an interrupted run leaves a usable model.
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch

from .augment import PHOTOMETRIC, Sample, augment
from .dataset import Dataset, DatasetError, Frame, load_dataset
from .evaluate import evaluate_frames
from .infer import FORMAT, Detector
from .model import CONFIGS, IMAGE_SIZE, INPUTS, build_model, state_dict_of, to_input

LOSSES = ("loss_objectness", "loss_rpn_box_reg", "loss_classifier", "loss_box_reg", "loss_yaw")


def heldout_split(n: int, seed: int = 0, fraction: float = 0.1, max_blocks: int = 50) -> tuple[list[int], list[int]]:
    """(train, held-out) frame indices: the frames cut into up to ``max_blocks`` contiguous
    blocks, ``fraction`` of the blocks (at least one, when there are two frames or more) held out
    at random."""
    if n < 2:
        return list(range(n)), []
    blocks = np.array_split(np.arange(n), min(n, max_blocks))
    k = max(1, round(fraction * len(blocks)))
    held = set(np.random.default_rng(seed).choice(len(blocks), size=k, replace=False).tolist())
    train = [int(i) for b, block in enumerate(blocks) if b not in held for i in block]
    test = [int(i) for b, block in enumerate(blocks) if b in held for i in block]
    return train, test


def _box(frame: Frame) -> tuple[float, float, float, float] | None:
    """A positive's box clipped to the image; None for a negative."""
    if not (frame.visible and frame.box is not None):
        return None
    x1, y1, x2, y2 = frame.box
    return (max(0.0, x1), max(0.0, y1), min(float(IMAGE_SIZE[1]), x2), min(float(IMAGE_SIZE[0]), y2))


def _degenerate(frame: Frame) -> bool:
    """A positive whose box is under 1 px wide or high: torchvision refuses such targets."""
    box = _box(frame)
    return box is not None and (box[2] - box[0] < 1 or box[3] - box[1] < 1)


def _sample(frame: Frame) -> Sample:
    box = _box(frame)
    corners = frame.label.get("corners") if box is not None else None
    return Sample(frame.rgb, frame.depth, box, frame.yaw if box is not None else None, None if corners is None else np.asarray(corners, float))


def _target(s: Sample) -> dict[str, torch.Tensor]:
    if s.box is None:
        return {"boxes": torch.zeros((0, 4)), "labels": torch.zeros((0,), dtype=torch.int64), "yaw": torch.zeros((0,))}
    return {"boxes": torch.tensor([s.box], dtype=torch.float32), "labels": torch.ones((1,), dtype=torch.int64), "yaw": torch.tensor([s.yaw], dtype=torch.float32)}


def plain(obj: Any) -> Any:
    """``obj`` as only dicts, lists, str, int, float, bool and None (numpy scalars, str
    subclasses such as ``torch.__version__`` and tuples converted): what ``weights_only`` loads."""
    if isinstance(obj, dict):
        return {str(k): plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [plain(v) for v in obj]
    if obj is None or type(obj) in (bool, int, float, str):
        return obj
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return float(obj)
    if isinstance(obj, str):
        return str(obj)
    raise TypeError(f"{type(obj).__name__} cannot go into a weights-only model file")


def _atomic_save(obj: Any, out: Path) -> None:
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f"{out.name}.{os.getpid()}.partial")
    torch.save(obj, tmp)
    os.replace(tmp, out)


def losses_png_path(out: Path) -> Path:
    """``<out stem>.losses.png`` next to the model."""
    return out.with_name(f"{out.stem}.losses.png")


_COLOURS = [(200, 120, 0), (0, 160, 255), (40, 170, 40), (180, 60, 200), (30, 30, 220), (90, 90, 90)]


def plot_losses(history: dict[str, list[float]], path: Path, title: str = "") -> None:
    """The loss curves (moving average, log scale) drawn with cv2: matplotlib is not installed."""
    w, h, left, right, top, bottom = 900, 480, 70, 190, 30, 40
    img = np.full((h, w, 3), 255, np.uint8)
    series = {k: np.asarray(v, np.float64) for k, v in history.items() if len(v)}
    n = max((len(v) for v in series.values()), default=0)
    cv2.putText(img, title, (left, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.rectangle(img, (left, top), (w - right, h - bottom), (0, 0, 0), 1)
    if n >= 1:
        window = max(1, n // 50)
        smooth = {k: np.convolve(np.maximum(v, 1e-6), np.ones(window) / window, mode="valid") for k, v in series.items()}
        lo = math.floor(math.log10(min(float(s.min()) for s in smooth.values())))
        hi = math.ceil(math.log10(max(float(s.max()) for s in smooth.values())))
        hi = max(hi, lo + 1)
        px, py = w - right - left, h - bottom - top

        def xy(i: float, v: float) -> tuple[int, int]:
            return (left + round(px * i / max(n - 1, 1)), top + round(py * (hi - math.log10(v)) / (hi - lo)))

        for e in range(lo, hi + 1):
            y = xy(0, 10.0**e)[1]
            cv2.line(img, (left, y), (w - right, y), (225, 225, 225), 1)
            cv2.putText(img, f"1e{e}", (8, y + 4), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
        for t in np.linspace(0, n - 1, 6):
            x = xy(t, 1.0)[0]
            cv2.putText(img, str(int(t)), (x - 10, h - bottom + 16), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
        cv2.putText(img, "iteration", (left + px // 2 - 30, h - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
        for c, (k, s) in enumerate(smooth.items()):
            colour = _COLOURS[c % len(_COLOURS)]
            pts = np.array([xy(i + window - 1, v) for i, v in enumerate(s)], np.int32)
            cv2.polylines(img, [pts.reshape(-1, 1, 2)], False, colour, 1, cv2.LINE_AA)
            cv2.putText(img, k, (w - right + 10, top + 14 + 18 * c), cv2.FONT_HERSHEY_SIMPLEX, 0.45, colour, 1, cv2.LINE_AA)
    tmp = path.with_name(f"{path.stem}.{os.getpid()}.partial.png")
    if cv2.imwrite(str(tmp), img):
        os.replace(tmp, path)


class _Progress:
    """Progress towards the budget that ends training first (wall clock or iterations), with an
    ETA: tqdm when it is installed, else one status line every few seconds; nothing when stderr is
    not a terminal (logs, pipes)."""

    STEPS = 1000

    def __init__(self, enabled: bool):
        self.enabled = enabled and sys.stderr.isatty()
        self.n, self._last = 0, 0.0
        self.bar = None
        if self.enabled:
            try:
                from tqdm import tqdm

                self.bar = tqdm(total=self.STEPS, dynamic_ncols=True, file=sys.stderr, bar_format="{l_bar}{bar}| {elapsed}<{remaining} {postfix}")
            except ImportError:
                pass

    def update(self, fraction: float, postfix: str) -> None:
        """``fraction`` of the budget is spent, after one more iteration."""
        self.n += 1
        if not self.enabled:
            return
        postfix = f"it {self.n} {postfix}"
        if self.bar is not None:
            self.bar.set_postfix_str(postfix, refresh=False)
            self.bar.update(max(0, min(self.STEPS, int(fraction * self.STEPS)) - self.bar.n))
        elif time.monotonic() - self._last > 5.0:
            self._last = time.monotonic()
            print(f"\r{100 * fraction:3.0f} % {postfix}", end="", file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
        elif self.enabled and self.n:
            print(file=sys.stderr)


def auto_recipe(metadata: dict[str, str]) -> tuple[str, str]:
    """The input and photometric augmentation measured best for the dataset's grasped part: for a
    bar handle (the dataset learned to read the yaw from the part's own axis) ``rgbd-relief`` and
    ``surface`` — with ``rgbd``/``knob``, a detector trained on drawer 1 found drawer 2's bar in 0
    of 20 grasp trials, with these in 15 — else (a knob) ``rgbd`` and ``knob``, as measured on the
    locks."""
    try:
        cue = json.loads(metadata.get("yaw_prior") or "{}").get("cue")
    except (ValueError, AttributeError):
        cue = None
    return ("rgbd-relief", "surface") if cue == "part_axis" else ("rgbd", "knob")


def train(
    dataset_path: os.PathLike | str,
    config: str,
    out: os.PathLike | str,
    minutes: float = 10.0,
    input: str = "rgb",
    photometric: str = "none",
    rotation: bool = False,
    batch: int = 8,
    seed: int = 0,
    lr: float = 2e-3,
    iterations: int | None = None,
    weight_decay: float = 1e-4,
    warmup: int = 100,
    checkpoint_every_s: float = 120.0,
    score_threshold: float = 0.5,
    progress: bool = True,
) -> dict[str, Any]:
    """Trains ``config`` on the dataset for ``minutes`` of wall-clock (or ``iterations``, if that
    comes first) and writes the model file to ``out``; returns its ``meta``. On Ctrl-C the model
    so far is written, a line on stderr says where, and KeyboardInterrupt propagates.

    ``input``/``photometric`` ``"auto"`` choose by the dataset's grasped part (:func:`auto_recipe`)."""
    if config not in CONFIGS:
        raise ValueError(f"unknown config '{config}' (expected one of {', '.join(CONFIGS)})")
    if input not in (*INPUTS, "auto"):
        raise ValueError(f"unknown input '{input}' (expected one of {', '.join(INPUTS)} or auto)")
    if photometric not in (*PHOTOMETRIC, "auto"):
        raise ValueError(f"unknown photometric augmentation '{photometric}' (expected one of {', '.join(PHOTOMETRIC)} or auto)")
    if not minutes > 0 or (iterations is not None and iterations < 1) or batch < 1:
        raise ValueError(f"minutes must be > 0, iterations and batch >= 1 (got {minutes}, {iterations}, {batch})")
    out = Path(out)
    ds: Dataset = load_dataset(dataset_path)
    recipe = auto_recipe(ds.metadata)
    input, photometric = (recipe[0] if input == "auto" else input), (recipe[1] if photometric == "auto" else photometric)
    if (ds.height, ds.width) != IMAGE_SIZE:
        raise DatasetError(f"{ds.path}: images of another size: {ds.width}x{ds.height}, the detector is built for {IMAGE_SIZE[1]}x{IMAGE_SIZE[0]}")
    torch.manual_seed(seed)
    # An iteration budget gives the same model on the same machine (a wall-clock one cannot).
    torch.use_deterministic_algorithms(True, warn_only=True)
    rng = np.random.default_rng(seed)
    train_idx, held_idx = heldout_split(len(ds.frames), seed)
    usable = [i for i in train_idx if not _degenerate(ds.frames[i])]
    if not usable:
        raise DatasetError(f"{ds.path}: no usable training frames ({len(train_idx)} outside the held-out split, all with boxes under 1 px)")

    m = ds.metadata
    principal = (float(m.get("cx", IMAGE_SIZE[1] / 2)), float(m.get("cy", IMAGE_SIZE[0] / 2)))
    if rotation and abs(float(m.get("fx", 1.0)) - float(m.get("fy", 1.0))) > 1e-6 * float(m.get("fx", 1.0)):
        raise DatasetError(f"{ds.path}: in-plane rotation is a camera roll only for fx = fy (fx {m.get('fx')}, fy {m.get('fy')}); train without it")
    model = build_model(config, input).train()
    params = [p for p in model.parameters() if p.requires_grad]
    opt = torch.optim.AdamW(params, lr=lr, weight_decay=weight_decay)
    history: dict[str, list[float]] = {k: [] for k in (*LOSSES, "total")}
    summary: dict[str, Any] = {
        "config": config,
        "input": input,
        "photometric": photometric,
        "rotation": rotation,
        "batch": batch,
        "seed": seed,
        "lr": lr,
        "weight_decay": weight_decay,
        "warmup": warmup,
        "budget_minutes": float(minutes),
        "iterations_cap": iterations if iterations is not None else 0,
        # What ends training and spans the schedule: an iteration budget (reproducible; the
        # minutes only cap it) or the wall clock.
        "budget": "iterations" if iterations is not None else "minutes",
        "dataset_path": str(ds.path),
        "train_frames": len(usable),
        "heldout_frames": len(held_idx),
        "heldout_indices": [ds.frames[i].index for i in held_idx],
        "skipped_degenerate": len(train_idx) - len(usable),
        "torch": str(torch.__version__),
    }
    state = {"iteration": 0, "start": time.monotonic(), "skipped_nonfinite": 0}

    def save(status: str, heldout: dict[str, Any] | None = None) -> dict[str, Any]:
        elapsed = time.monotonic() - state["start"]
        it = state["iteration"]
        final = {k: float(np.mean(v[-20:])) for k, v in history.items() if v}
        meta: dict[str, Any] = dict(ds.metadata)
        meta["training"] = dict(
            summary, status=status, iterations=it, minutes=elapsed / 60.0, seconds_per_iteration=elapsed / it if it else None, final_losses=final, skipped_nonfinite=state["skipped_nonfinite"]
        )
        meta["heldout"] = heldout
        _atomic_save({"format": FORMAT, "config": config, "input": input, "image_size": list(IMAGE_SIZE), "state_dict": state_dict_of(model), "meta": plain(meta)}, out)
        plot_losses(history, losses_png_path(out), f"{out.name}: {config}/{input}/{photometric}, {it} it, {elapsed / 60:.1f} min")
        return meta

    budget_s = minutes * 60.0
    bar = _Progress(progress)
    order: list[int] = []
    last_checkpoint = time.monotonic()
    try:
        while True:
            it = state["iteration"]
            elapsed_frac = (time.monotonic() - state["start"]) / budget_s
            # With an iteration budget the schedule follows the iterations alone, and the
            # minutes are only a cap (a capped run says so in its status).
            frac = it / iterations if iterations else elapsed_frac
            if frac >= 1.0:
                break
            if elapsed_frac >= 1.0:
                state["capped"] = True
                break
            for g in opt.param_groups:
                g["lr"] = lr * min(1.0, (it + 1) / max(warmup, 1)) * 0.5 * (1.0 + math.cos(math.pi * frac))
            samples = []
            while len(samples) < batch:
                if not order:
                    order = rng.permutation(usable).tolist()
                samples.append(augment(_sample(ds.frames[order.pop()]), rng, photometric, rotation=rotation, principal=principal))
            images = [to_input(s.rgb, s.depth, input) for s in samples]
            losses = model(images, [_target(s) for s in samples])
            total = sum(losses.values())
            if not torch.isfinite(total):
                state["skipped_nonfinite"] += 1
                if state["skipped_nonfinite"] > 20:
                    raise FloatingPointError(f"training diverged: {state['skipped_nonfinite']} non-finite losses (try a lower --lr)")
                continue
            opt.zero_grad(set_to_none=True)
            total.backward()
            torch.nn.utils.clip_grad_norm_(params, 10.0)
            opt.step()
            values = {k: v.detach().item() for k, v in losses.items()}
            for k in LOSSES:
                history[k].append(values[k])
            history["total"].append(total.detach().item())
            state["iteration"] += 1
            spent = max((time.monotonic() - state["start"]) / budget_s, (it + 1) / iterations if iterations else 0.0)
            bar.update(spent, f"loss {history['total'][-1]:.3f} cls {values['loss_classifier']:.3f} box {values['loss_box_reg']:.3f} yaw {values['loss_yaw']:.3f} lr {opt.param_groups[0]['lr']:.1e}")
            if time.monotonic() - last_checkpoint >= checkpoint_every_s:
                save("checkpoint")
                last_checkpoint = time.monotonic()
    except KeyboardInterrupt:
        bar.close()
        save("interrupted")
        print(f"interrupted after {state['iteration']} iterations: the model so far is in {out} (no held-out metrics)", file=sys.stderr)
        raise
    bar.close()
    if state.get("capped"):
        summary["capped_by_minutes"] = True
        print(f"the {minutes:g}-minute cap ended training after {state['iteration']} of {iterations} iterations", file=sys.stderr)
    save("evaluating")  # the weights are final; a Ctrl-C during the evaluation keeps them
    try:
        detector = Detector(model.eval(), config, input)
        heldout = evaluate_frames(detector, [ds.frames[i] for i in held_idx], score_threshold) if held_idx else None
    except KeyboardInterrupt:
        print(f"interrupted during the held-out evaluation: the trained model is in {out} (no held-out metrics)", file=sys.stderr)
        raise
    return save("done", heldout)


__all__ = ["LOSSES", "heldout_split", "losses_png_path", "plain", "plot_losses", "train"]
