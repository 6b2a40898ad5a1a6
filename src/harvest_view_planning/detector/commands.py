"""``hvp detect data|train|confidence|image``: the fruit detector's subcommands.

Registered by :func:`add_detect_parser` from ``hvp``'s parser; torch is imported only when a
subcommand that needs it runs.
"""
from __future__ import annotations

import shlex
import sys
from pathlib import Path

from ..common.jsonio import info, print_json


def _out(args, obj, text_lines) -> None:
    if args.json:
        print_json(obj)
    else:
        for line in text_lines:
            info(line)


def _command_line() -> str:
    return "hvp " + " ".join(shlex.quote(a) for a in sys.argv[1:]) if sys.argv and sys.argv[0].endswith("hvp") else ""


def cmd_detect_data(args) -> int:
    from .data import DataSpec, generate_data
    spec = DataSpec(scenes=args.scenes, seed=args.seed, views=args.views)
    data = generate_data(spec)
    path = data.save(args.out)
    summary = {**data.summary(), "out": str(path), "mb": round(path.stat().st_size / 1e6, 1)}
    _out(args, summary, [f"{summary['images']} images of {summary['scenes']} train scenes, {summary['boxes']} fruit "
                         f"boxes; target visible-fraction histogram [0, <.25, <.5, <.75, <.95, 1] "
                         f"{summary['target_quality_histogram']}; wrote {path} ({summary['mb']} MB)"])
    return 0


def cmd_detect_train(args) -> int:
    import torch

    from .data import DataSpec, DetectorData, generate_data
    from .train import TrainConfig, train_detector
    torch.set_num_threads(args.threads)
    if args.data:
        data = DetectorData.load(args.data)
    else:
        data = generate_data(DataSpec(scenes=args.scenes, seed=args.seed))
    cfg = TrainConfig(seed=args.seed, **({"steps": args.steps} if args.steps else {}),
                      **({"batch_size": args.batch_size} if args.batch_size else {}))
    metrics = train_detector(data, args.out, cfg, command=_command_line())
    v = metrics["final_val"]
    summary = {k: val for k, val in metrics.items() if k != "history"}
    _out(args, summary, [
        f"trained {metrics['steps']} steps on {metrics['images']['train']} images in {metrics['train_time_s']:.0f} s "
        f"({metrics['threads']} thread(s)); {metrics['parameters']} parameters, {metrics['model_mb']} MB",
        f"validation ({metrics['images']['val']} images): AP50 {v.get('ap50', float('nan')):.3f} on fruits >= 50 % "
        f"visible, recall {v.get('recall50', float('nan')):.3f}; target score vs visible fraction: MAE "
        f"{v.get('target_score_mae', float('nan')):.3f}, correlation {v.get('target_score_corr', float('nan')):.3f}",
        f"wrote {metrics['model']}, {metrics['loss_plot']}, {Path(args.out) / 'metrics.json'}"])
    return 0


def cmd_detect_confidence(args) -> int:
    from .confidence import ConfidenceSpec, markdown_table, run_confidence
    spec = ConfidenceSpec(planner=args.planner, checkpoint=args.checkpoint, model=args.model, scenes=args.scenes,
                          seed=args.seed, crop=args.crop, occlusion=args.occlusion, density=args.density,
                          max_steps=args.max_steps, min_score=args.min_score, out=Path(args.out) if args.out else None,
                          yolo=args.yolo, yolo_imgsz=args.yolo_imgsz)
    from ..common.parallel import check_workers
    check_workers(args.workers, args.ray_address)
    summary = run_confidence(spec, workers=args.workers, address=args.ray_address)
    files = summary.get("files", {})
    _out(args, summary, [markdown_table(summary)] + ([f"wrote {', '.join(files.values())}"] if files else []))
    return 0


def cmd_detect_image(args) -> int:
    import cv2
    import torch

    from ..errors import HvpError
    from ..common.images import write_png
    from .draw import draw_detections
    from .model import load_detector
    from .shipped import shipped_detector
    torch.set_num_threads(1)
    if not Path(args.image).is_file():
        raise HvpError(f"no image file {args.image}")
    bgr = cv2.imread(args.image, cv2.IMREAD_COLOR)
    if bgr is None:
        raise HvpError(f"cannot read an image from {args.image}")
    rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    detector = load_detector(args.model or shipped_detector())
    dets = detector.detect(rgb, min_score=args.min_score)
    result = {"image": args.image, "width": rgb.shape[1], "height": rgb.shape[0],
              "detections": [d.to_dict() for d in dets]}
    if args.out:
        result["annotated"] = str(write_png(args.out, draw_detections(rgb, dets)))
    _out(args, result, [f"{len(dets)} detection(s) in {args.image} ({rgb.shape[1]}x{rgb.shape[0]}):"]
         + [f"  {d.class_name} {d.score:.2f} at x {d.box[0]:.0f}-{d.box[2]:.0f}, y {d.box[1]:.0f}-{d.box[3]:.0f}"
            for d in dets] + ([f"wrote {result['annotated']}"] if args.out else []))
    return 0


def add_detect_parser(sub) -> None:
    """Add ``detect`` and its subcommands to ``hvp``'s subparsers."""
    from ..world.config import OCCLUSION_LEVELS
    from ..common.parallel import add_worker_arguments
    g = sub.add_parser("detect", help="the fruit detector: data, training, confidence before/after planning")
    gs = g.add_subparsers(dest="detect_command", required=True)

    d = gs.add_parser("data", help="render and label detector training images from train scenes")
    d.add_argument("--scenes", type=int, default=900, help="train scenes (crops and occlusion levels in turn)")
    d.add_argument("--seed", type=int, default=0, help="first train scene")
    d.add_argument("--views", type=int, default=6, help="camera poses per scene")
    d.add_argument("--out", required=True, help="output .npz file")
    d.add_argument("--json", action="store_true", help="print the result as one JSON object on stdout")
    d.set_defaults(func=cmd_detect_data)

    t = gs.add_parser("train", help="train the detector (CPU, deterministic for a seed)")
    t.add_argument("--data", default=None, help=".npz from 'hvp detect data' (default: generate --scenes now)")
    t.add_argument("--scenes", type=int, default=900, help="train scenes to generate when --data is not given")
    t.add_argument("--out", required=True, help="run folder for detector.pt, loss.png and metrics.json")
    t.add_argument("--steps", type=int, default=None, help="training steps (default 1200)")
    t.add_argument("--batch-size", type=int, default=None, help="images per step (default 32)")
    t.add_argument("--seed", type=int, default=0, help="seed of the split, sampling and initialisation")
    t.add_argument("--threads", type=int, default=1, help="torch CPU threads (default 1)")
    t.add_argument("--json", action="store_true", help="print the result as one JSON object on stdout")
    t.set_defaults(func=cmd_detect_train)

    c = gs.add_parser("confidence", help="detector confidence in the target at the initial vs the final viewpoint")
    c.add_argument("--planner", choices=("act", "expert", "random", "rvp"), default="expert")
    c.add_argument("--checkpoint", default=None, help="ACT checkpoint (default: the shipped one)")
    c.add_argument("--model", default=None, help="detector model (default: the shipped models/detector.pt)")
    c.add_argument("--yolo", action="store_true",
                   help="--model is an Ultralytics YOLO weights file of your own (the optional extra: make yolo)")
    c.add_argument("--yolo-imgsz", type=int, default=320, help="--yolo: the model's input size")
    c.add_argument("--scenes", type=int, default=27, help="test episodes")
    c.add_argument("--seed", type=int, default=0, help="first test scene offset (scene 1000000 + seed + i)")
    c.add_argument("--crop", default="all", help="a crop, or 'all' (in turn)")
    c.add_argument("--occlusion", default="mixed", help=f"{', '.join(OCCLUSION_LEVELS)} or mixed")
    c.add_argument("--density", type=int, default=None, help="test viewpoint density (default 72)")
    c.add_argument("--max-steps", type=int, default=50)
    c.add_argument("--min-score", type=float, default=0.05, help="ignore detections scoring below this")
    c.add_argument("--out", default=None, help="folder for episodes.csv, summary.json/.md and the PNGs")
    add_worker_arguments(c)
    c.add_argument("--json", action="store_true", help="print the result as one JSON object on stdout")
    c.set_defaults(func=cmd_detect_confidence)

    i = gs.add_parser("image", help="run the detector on one image file")
    i.add_argument("image", help="PNG or JPEG (RGB)")
    i.add_argument("--model", default=None, help="detector model (default: the shipped one)")
    i.add_argument("--min-score", type=float, default=0.25)
    i.add_argument("--out", default=None, help="write the image with its detections drawn here (PNG)")
    i.add_argument("--json", action="store_true", help="print the result as one JSON object on stdout")
    i.set_defaults(func=cmd_detect_image)

