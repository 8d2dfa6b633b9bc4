"""``python -m ec_perception.detector train|eval|export|show``: the detector's command line.

The Rust ``ec`` binary wraps these (``ec train detector``, ``ec eval detector``, ``ec dataset
export|show``) by spawning this module, so the arguments are a contract. A user's mistake (a
missing or wrong file, a bad value) prints one line ``error: …`` on stderr and exits 2, never a
traceback; Ctrl-C (or SIGTERM) during training keeps the model so far and exits 130 (143). torch is imported only
after the arguments are checked, so a mistyped command answers at once.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, NoReturn

from ..recording import RecordingError
from .errors import DatasetError, ModelFileError, OutputError, check_image_out

EXIT_USAGE = 2
#: A missing, corrupt or refused input file, or an output that cannot be written (the README's 1).
EXIT_ERROR = 1


class _Parser(argparse.ArgumentParser):
    """argparse whose errors are one line (``error: …``), as the ``ec`` wrapper expects."""

    def error(self, message: str) -> NoReturn:
        print(f"error: {message} (see --help)", file=sys.stderr)
        raise SystemExit(EXIT_USAGE)


def _number(kind: type, ok: Callable[[Any], bool], bound: str) -> Callable[[str], Any]:
    """An argparse type: ``kind(text)`` where ``ok`` holds; its errors say what was expected."""
    noun = "number" if kind is float else "whole number"

    def parse(text: str):
        try:
            v = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"'{text}' is not a {noun}") from None
        if not ok(v):
            raise argparse.ArgumentTypeError(f"must be {bound}, got {text}")
        return v

    return parse


_positive_float = _number(float, lambda v: v > 0 and v != float("inf"), "> 0")
_positive_int = _number(int, lambda v: v >= 1, ">= 1")
_unit_float = _number(float, lambda v: 0.0 <= v <= 1.0, "in [0, 1]")


def parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog="python -m ec_perception.detector",
        description="The grasp detector (Faster R-CNN with a yaw head, trained from scratch): train, evaluate, export and show datasets.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="examples:\n"
        "  python -m ec_perception.detector train --dataset runs/vision/knob.mcap --config fast --out runs/models/knob.pt --minutes 10\n"
        "  python -m ec_perception.detector eval --model runs/models/knob.pt --dataset runs/vision/knob-test.mcap\n"
        "  python -m ec_perception.detector export runs/vision/knob.mcap --coco runs/coco/knob\n"
        "  python -m ec_perception.detector show runs/vision/knob.mcap --out knob-sheet.png",
    )
    sub = p.add_subparsers(dest="command", required=True, metavar="train|eval|check|export|show")

    def command(name: str, help: str, examples: list[str], description: str | None = None) -> argparse.ArgumentParser:
        """A subcommand whose --help ends with its example command lines."""
        epilog = ("examples:\n" if len(examples) > 1 else "example:\n") + "\n".join(f"  python -m ec_perception.detector {name} {e}" for e in examples)
        return sub.add_parser(name, help=help, formatter_class=argparse.RawDescriptionHelpFormatter, description=description, epilog=epilog)

    t = command(
        "train",
        "train a detector on a dataset MCAP and write the model file",
        [
            "--dataset runs/vision/knob.mcap --config fast --out runs/models/knob.pt",
            "--dataset D.mcap --config fast --out M.pt --input rgbd --photometric none --minutes 20",
            "--dataset D.mcap --config r50fpn --out M.pt --iterations 3   # a smoke test",
        ],
        "Trains from scratch on CPU for a wall-clock budget (AdamW, warm-up, cosine over the budget), holds out ~10%% of the\n"
        "frames in contiguous blocks and stores their metrics in the model. Writes the model at least every 2 minutes and on\n"
        "Ctrl-C, and the loss curves as <out stem>.losses.png.",
    )
    t.add_argument("--dataset", required=True, metavar="D", help="dataset MCAP written by `ec augment vision`")
    t.add_argument("--config", required=True, choices=("fast", "r50fpn"), help="fast: the small CPU network; r50fpn: the paper's ResNet-50-FPN")
    t.add_argument("--out", required=True, metavar="M", help="model file to write (e.g. runs/models/knob.pt)")
    t.add_argument("--minutes", type=_positive_float, default=10.0, help="wall-clock training budget (default 10)")
    t.add_argument("--iterations", type=_positive_int, default=None, metavar="N", help="stop after N iterations if that comes before the budget")
    t.add_argument(
        "--input",
        choices=("rgb", "rgbd", "rgbd-relief", "auto"),
        default="rgb",
        help="rgb; rgbd with depth as a 4th channel; rgbd-relief with also the depth's relief as a 5th; auto: rgbd-relief for a bar handle's dataset, else rgbd (default rgb)",
    )
    t.add_argument(
        "--photometric",
        choices=("none", "colour", "knob", "surface", "scene", "auto"),
        default="none",
        help="colour: hue, saturation, grayscale, brightness/contrast, blur (slows the yaw head's learning a lot); knob: colour plus a random colour for the part in the box; surface: knob plus, by chance, a random colour for the plane the part stands on; scene: colour plus "
        "channel shuffles, pasted raised blobs, erasing, background blends and depth noise; auto: surface for a bar handle's dataset, else knob; default none",
    )
    t.add_argument("--rotate", action="store_true", help="in-plane rotation about the principal point (a camera roll; the yaw turns with it)")
    t.add_argument("--seed", type=int, default=0, help="seed of the split, the augmentation and the initialisation (default 0)")
    t.add_argument("--batch", type=_positive_int, default=8, help="images per iteration (default 8)")
    t.add_argument("--lr", type=_positive_float, default=2e-3, help="peak AdamW learning rate (default 2e-3)")
    t.add_argument("--quiet", action="store_true", help="no progress bar")

    e = command(
        "eval",
        "evaluate a model file on a dataset MCAP",
        ["--model runs/models/knob.pt --dataset runs/vision/knob-test.mcap", "--model M.pt --dataset D.mcap --json > metrics.json"],
        "Runs the model on every frame: recall at IoU >= 0.5 of the top box on positives, false positives on negatives,\ncentre and yaw errors of matched top boxes, inference time per frame.",
    )
    e.add_argument("--model", required=True, metavar="M", help="model file written by train")
    e.add_argument("--dataset", required=True, metavar="D", help="dataset MCAP")
    e.add_argument("--json", action="store_true", help="print the metrics as JSON instead of a table")
    e.add_argument("--score-threshold", type=_unit_float, default=0.5, help="a top box counts from this score on (default 0.5)")
    e.add_argument("--rotate", type=float, default=None, metavar="DEG", help="evaluate on a copy of the set rolled about the optical axis by DEG")

    x = command(
        "export",
        "export a dataset MCAP as COCO (annotations.json + PNGs)",
        ["runs/vision/knob.mcap --coco runs/coco/knob"],
        "Writes DIR/annotations.json (category 'grasp'; each annotation also has 'yaw' in radians and 'visible'),\n"
        "DIR/images/*.png (colour) and DIR/depth/*.png (16-bit millimetres). Negatives are images without annotations.",
    )
    x.add_argument("dataset", metavar="D", help="dataset MCAP")
    x.add_argument("--coco", required=True, metavar="DIR", help="folder to write")

    s = command(
        "show",
        "draw a contact sheet of a dataset's labelled frames",
        ["runs/vision/knob.mcap --out knob-sheet.png"],
        "A grid of frames spread evenly over the dataset with the boxes, the yaw (a line through the centre) and the\nnegatives (red border, reason) drawn.",
    )
    s.add_argument("dataset", metavar="D", help="dataset MCAP")
    s.add_argument("--out", required=True, metavar="PNG", help="image to write")
    s.add_argument("--columns", type=_positive_int, default=8, help="default 8")
    s.add_argument("--rows", type=_positive_int, default=4, help="default 4")
    s.add_argument("--seed", type=int, default=0, help="which frame of each slice (default 0)")

    st = command(
        "strip",
        "a strip of wrist-camera frames from grasp-trial recordings with the detections drawn",
        ["a.mcap b.mcap --label augmented --label baseline --out strip.png"],
    )
    st.add_argument("recordings", nargs="+", metavar="MCAP", help="grasp-trial recordings")
    st.add_argument("--label", action="append", default=[], help="one per recording")
    st.add_argument("--out", required=True, metavar="PNG", help="image to write")

    cl = command(
        "clip",
        "a trial's wrist-camera frames as an animated GIF with the detections drawn, beside the third-person view where the trial recorded one (`ec trials … --record-view 200`)",
        ["runs/task/recordings/lock1-aug-*/lock1_clutter/trial-000.mcap --out clip.gif"],
    )
    cl.add_argument("recording", metavar="MCAP", help="a grasp or full-task trial's recording")
    cl.add_argument("--out", required=True, metavar="GIF", help="animation to write")

    c = command(
        "check",
        "load a model file as the sidecar does and say whether it can be used",
        ["--model runs/models/knob.pt"],
        "Reads the file with the weights-only loader and builds its network; exits 1 with one line if it cannot be used.\n`ec trials grasp` runs this once per model before its first trial.",
    )
    c.add_argument("--model", required=True, metavar="M", help="model file written by train")

    b = command(
        "bench",
        "training images/s and inference ms per frame of both configurations",
        ["--dataset runs/vision/knob.mcap --json"],
        "Measured in one run on frames of the dataset (batch 8, 2 threads); ec bench vision calls this.",
    )
    b.add_argument("--dataset", required=True, metavar="D", help="dataset MCAP")
    b.add_argument("--steps", type=_positive_int, default=3, help="timed training steps per configuration (default 3)")
    b.add_argument("--json", action="store_true", help="print one JSON object")
    return p


def _run(args: argparse.Namespace) -> int:
    if args.command == "train":
        from .train import train

        meta = train(
            args.dataset,
            args.config,
            args.out,
            minutes=args.minutes,
            input=args.input,
            photometric=args.photometric,
            rotation=args.rotate,
            batch=args.batch,
            seed=args.seed,
            lr=args.lr,
            iterations=args.iterations,
            progress=not args.quiet,
        )
        t, h = meta["training"], meta["heldout"]
        line = f"wrote {args.out}: {t['iterations']} iterations in {t['minutes']:.1f} min"
        if h and h.get("recall") is not None:
            line += f"; held-out recall {h['recall']:.1%}"
            if h.get("false_positive_rate") is not None:
                line += f", false positives {h['false_positive_rate']:.1%}"
            if h.get("yaw_error_deg_median") is not None:
                line += f", median yaw error {h['yaw_error_deg_median']:.1f} deg"
        print(line)
    elif args.command == "check":
        from .infer import Detector

        detector = Detector.load(args.model)
        print(f"{args.model}: a '{detector.config}' model, input '{detector.input}'")
    elif args.command == "eval":
        from .evaluate import evaluate, format_table

        result = evaluate(args.model, args.dataset, args.score_threshold, args.rotate)
        print(json.dumps(result, indent=2) if args.json else format_table(result))
    elif args.command == "export":
        from .dataset import export_coco, load_dataset

        ds = load_dataset(args.dataset)
        path = export_coco(ds, args.coco)
        print(f"wrote {path}: {len(ds)} images, {ds.positives} annotations")
    elif args.command == "strip":
        from .strip import trial_strip

        print(f"wrote {trial_strip(args.recordings, args.label, args.out)}")
    elif args.command == "clip":
        from .strip import trial_clip

        print(f"wrote {trial_clip(args.recording, args.out)}")
    elif args.command == "bench":
        from .bench import measure

        result = measure(args.dataset, steps=args.steps)
        print(json.dumps(result) if args.json else json.dumps(result, indent=2))
    elif args.command == "show":
        from .dataset import contact_sheet, load_dataset

        path = contact_sheet(load_dataset(args.dataset), args.out, args.columns, args.rows, args.seed)
        print(f"wrote {path}")
    return 0


def _terminate(signum: int, frame: object) -> None:
    """SIGTERM ends training like Ctrl-C: the model so far is written (exit 143, not 130)."""
    _received.append(signum)
    raise KeyboardInterrupt


_received: list[int] = []


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    signal.signal(signal.SIGTERM, _terminate)
    for path in (getattr(args, k, None) for k in ("dataset", "model")):
        if path is not None and not Path(path).exists():  # answered before torch's seconds of import
            print(f"error: {path}: no such file", file=sys.stderr)
            return EXIT_ERROR
    try:
        if getattr(args, "out", None) is not None and args.command in ("show", "strip"):
            check_image_out(args.out)
        return _run(args)
    except (DatasetError, ModelFileError, OutputError, RecordingError) as e:
        print(f"error: {str(e).splitlines()[0] if str(e) else type(e).__name__}", file=sys.stderr)
        return EXIT_ERROR
    except OSError as e:  # e.g. an output folder that cannot be written
        where = f"{e.filename}: " if e.filename else ""
        print(f"error: {where}{e.strerror or e}", file=sys.stderr)
        return EXIT_ERROR
    except KeyboardInterrupt:
        return 128 + (_received[-1] if _received else signal.SIGINT)


if __name__ == "__main__":
    sys.exit(main())
