"""``hvp detect confidence``: the detector's confidence in the target fruit at the initial and at
the final viewpoint of evaluation episodes (the paper's YOLOv8 figure: banana 0.30 -> 0.62).

The episodes are those of ``hvp evaluate`` (same harness, same test-split scenes, same planner
set-up). After each episode the scene is rendered at the camera's full size (640x480 by default)
from the first and the last camera pose of the episode, and the detector runs on both images.

Target confidence of an image: the score of the detection matched to the target fruit, where the
match is the detection with the highest IoU with the target's *full* box (the projection of its
whole mesh, occluders ignored, clipped to the image), if that IoU is >= 0.3 and no other fruit's
visible box overlaps the detection more; 0 when no detection matches (the fruit is missed).
Detections scoring below ``min_score`` (0.05) are not considered.
"""
from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import HvpError
from ..common.jsonio import finite as _finite
from .boxes import MATCH_IOU, MIN_BOX_PIXELS, boxes_from_segmentation, match_target, projected_box

DETECTED_AT = 0.25  # "detected" in the table: a matched score at least this (YOLO's default threshold)


@dataclass
class ConfidenceSpec:
    planner: str = "expert"
    checkpoint: str | None = None
    model: str | None = None  # detector file; None = the shipped one
    yolo: bool = False  # model is an Ultralytics YOLO weights file (the optional extra)
    yolo_imgsz: int = 320
    scenes: int = 27
    seed: int = 0
    crop: str = "all"
    occlusion: str = "mixed"
    density: int | None = None
    max_steps: int = 50
    min_score: float = 0.05
    examples: int = 6  # episodes shown in examples.png
    out: Path | None = None

    def __post_init__(self):
        if self.scenes < 1:
            raise HvpError(f"--scenes must be >= 1, got {self.scenes}")
        if not 0.0 <= self.min_score < 1.0:
            raise HvpError(f"min_score must be in [0, 1), got {self.min_score}")


def view_confidence(world, t_world_cam: np.ndarray, detector, width: int, height: int, vfov_deg: float,
                    min_score: float = 0.05) -> dict:
    """Render the built scene from ``t_world_cam``, detect, and match the target.

    Returns a dict with the image, detections, target's full box, matched index, its score and IoU."""
    frame = world.render(t_world_cam, width, height, segmentation=True)
    dets = detector.detect(frame.rgb, min_score=min_score)
    scene = world.scene
    target_box = projected_box(scene.target_vertices_world(), t_world_cam, width, height, vfov_deg)
    fruit_ids = [bid for bid, b in zip(world.body_ids, scene.bodies) if b.kind == "fruit"]
    scale = (width / detector.config.width) ** 2
    others = [box for box, _ in boxes_from_segmentation(frame.segmentation, fruit_ids,
                                                         int(MIN_BOX_PIXELS * scale)).values()]
    idx, match_iou = match_target(dets, target_box, others, MATCH_IOU)
    return {"rgb": frame.rgb, "detections": dets, "target_box": target_box, "match": idx, "iou": match_iou,
            "confidence": 0.0 if idx is None else float(dets[idx].score)}


class ConfidenceHook:
    """Scores both ends of each evaluation episode (an ``EpisodeHook`` of ``hvp evaluate``): each
    worker loads the detector once; an episode gives its row (evaluate's columns and the
    confidence ones) and its two views (for examples.png)."""

    def __init__(self, spec: ConfidenceSpec, shot_seeds=()):
        self.spec = spec
        self.shot_seeds = set(shot_seeds)  # the episodes examples.png shows: only theirs carry the images back
        self.results: list[dict] = []

    def open(self):
        import torch

        from .model import open_detector
        torch.set_num_threads(1)
        return open_detector(self.spec.model, self.spec.yolo, self.spec.yolo_imgsz)

    def __call__(self, detector, ep, sim) -> dict:
        from ..experiments.evaluate import episode_row
        cam = sim.config.camera
        row, views = episode_row(ep), {}
        for which, q in (("initial", ep.joints[0]), ("final", ep.joints[-1])):
            v = view_confidence(sim.world, sim.world.camera_pose_world(q), detector, cam.width, cam.height, cam.vfov_deg,
                                self.spec.min_score)
            views[which] = v
            row[f"{which}_confidence"] = v["confidence"]
            row[f"{which}_iou"] = round(v["iou"], 4)
            row[f"{which}_detections"] = len(v["detections"])
        return {"row": row, "views": views if int(row["seed"]) in self.shot_seeds else None}

    def gather(self, results: list) -> None:
        self.results = results


def example_seeds(plan, scenes: int, examples: int, one_per_crop: bool) -> list[int]:
    """The scene seeds examples.png shows: the first ``examples`` episodes, or with crops in
    turn the first episode of each crop (up to ``examples``)."""
    seeds, crops = [], set()
    for i in range(scenes):
        seed, scene, _ = plan.episode(i)
        if len(seeds) >= examples:
            break
        if not one_per_crop or scene.crop not in crops:
            seeds.append(int(seed))
            crops.add(scene.crop)
    return seeds


def run_confidence(spec: ConfidenceSpec, progress: bool = True, workers: int = 1, address: str | None = None) -> dict:
    """Run the episodes (on ``workers`` Ray workers, or the cluster at ``address``), score both
    ends of each; writes the report into ``spec.out`` if set. The same table whatever
    ``workers`` is."""
    from ..experiments.evaluate import EvalSpec, evaluate, training_seeds
    from .model import open_detector
    detector = open_detector(spec.model, spec.yolo, spec.yolo_imgsz)  # a bad model file fails here, before any episode
    seeds, checkpoint = training_seeds(spec.planner, spec.checkpoint)
    eval_spec = EvalSpec(planner=spec.planner, checkpoint=checkpoint, scenes=spec.scenes, seed=spec.seed,
                         crop=spec.crop, occlusion=spec.occlusion, density=spec.density, max_steps=spec.max_steps,
                         training_seeds=seeds)
    hook = ConfidenceHook(spec, example_seeds(eval_spec.scene_plan, spec.scenes, spec.examples, spec.crop == "all"))
    evaluation = evaluate(eval_spec, progress=progress, hook=hook, workers=workers, address=address)
    rows = [r["row"] for r in hook.results]
    shots = [(r["row"], r["views"]) for r in hook.results if r["views"] is not None]
    summary = {"planner": spec.planner, "checkpoint": checkpoint, "detector": str(detector.path),
               "episodes": len(rows), "success_rate": evaluation["success_rate"],
               "min_score": spec.min_score, "match_iou": MATCH_IOU, "detected_at": DETECTED_AT,
               "image_size": list(_camera_size()), "workers": evaluation["workers"],
               **summarise_confidence(rows)}
    if spec.out:
        summary["files"] = write_report(Path(spec.out), rows, summary, shots)
    return summary


def _camera_size() -> tuple[int, int]:
    from ..world.config import CameraConfig
    cam = CameraConfig()
    return cam.width, cam.height


def summarise_confidence(rows: list[dict]) -> dict:
    def block(rs):
        ini = np.array([r["initial_confidence"] for r in rs])
        fin = np.array([r["final_confidence"] for r in rs])
        return {"episodes": len(rs), "initial_confidence": float(ini.mean()), "final_confidence": float(fin.mean()),
                "gain": float((fin - ini).mean()),
                "initial_detected": float(np.mean(ini >= DETECTED_AT)), "final_detected": float(np.mean(fin >= DETECTED_AT)),
                "initial_visible_fraction": float(np.mean([r["initial_visible_fraction"] for r in rs])),
                "final_visible_fraction": float(np.mean([r["final_visible_fraction"] for r in rs])),
                "success_rate": float(np.mean([r["success"] for r in rs]))}
    crops = sorted({r["crop"] for r in rows}, key=lambda c: [r["crop"] for r in rows].index(c))
    return {"overall": block(rows), "per_crop": {c: block([r for r in rows if r["crop"] == c]) for c in crops}}


def markdown_table(summary: dict) -> str:
    lines = [f"Detector confidence in the target fruit, {summary['planner']} planner, {summary['episodes']} test "
             f"episodes (initial -> final viewpoint; detected = matched score >= {DETECTED_AT}).", "",
             "| crop | episodes | confidence initial | confidence final | detected initial | detected final "
             "| visible initial | visible final | success |",
             "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for name, b in [*summary["per_crop"].items(), ("**all**", summary["overall"])]:
        lines.append(f"| {name} | {b['episodes']} | {b['initial_confidence']:.2f} | {b['final_confidence']:.2f} | "
                     f"{b['initial_detected']:.0%} | {b['final_detected']:.0%} | {b['initial_visible_fraction']:.2f} | "
                     f"{b['final_visible_fraction']:.2f} | {b['success_rate']:.0%} |")
    return "\n".join(lines) + "\n"


def write_report(out: Path, rows: list[dict], summary: dict, shots) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    files = {"episodes": out / "episodes.csv", "summary": out / "summary.json", "table": out / "summary.md",
             "chart": out / "confidence_by_crop.png"}
    with open(files["episodes"], "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    files["table"].write_text(markdown_table(summary))
    _bar_chart(summary, files["chart"])
    if shots:
        files["examples"] = _examples(shots, out / "examples.png")
    files = {k: str(v) for k, v in files.items()}
    files_summary = {**summary, "files": files}
    files_summary.pop("examples", None)
    Path(files["summary"]).write_text(json.dumps(_finite(files_summary), indent=2) + "\n")
    return files




def _bar_chart(summary: dict, path: Path) -> Path:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    names = list(summary["per_crop"]) + ["all"]
    blocks = list(summary["per_crop"].values()) + [summary["overall"]]
    x = np.arange(len(names))
    fig, ax = plt.subplots(figsize=(max(5.0, 1.0 * len(names) + 2), 4))
    ini = [b["initial_confidence"] for b in blocks]
    fin = [b["final_confidence"] for b in blocks]
    ax.bar(x - 0.2, ini, 0.4, label="initial viewpoint", color="#d9822b")
    ax.bar(x + 0.2, fin, 0.4, label="final viewpoint", color="#2b8cd9")
    for xi, a, b in zip(x, ini, fin):
        ax.text(xi - 0.2, a + 0.01, f"{a:.2f}", ha="center", va="bottom", fontsize=7)
        ax.text(xi + 0.2, b + 0.01, f"{b:.2f}", ha="center", va="bottom", fontsize=7)
    ax.set_xticks(x, [f"{n}\n(n={b['episodes']})" for n, b in zip(names, blocks)], fontsize=8)
    ax.set_ylim(0, 1.08)
    ax.set_ylabel("mean detector confidence in the target")
    ax.set_title(f"Detector confidence in the target fruit before and after planning\n"
                 f"({summary['planner']} planner, {summary['episodes']} test episodes)", fontsize=10)
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _examples(shots, path: Path) -> Path:
    from ..common.images import hstack, label, vstack, write_png
    from .draw import draw_detections
    rows = []
    for row, views in shots:
        panels = []
        for which in ("initial", "final"):
            v = views[which]
            img = draw_detections(v["rgb"], v["detections"], v["match"], v["target_box"], scale=0.6, top_margin=20)
            conf = "target missed" if v["match"] is None else f"target {v['confidence']:.2f}"
            panels.append(label(img, f"{row['crop']} {row['seed']} {which}: {conf}, "
                                     f"visible {row[f'{which}_visible_fraction']:.2f}", scale=0.45))
        rows.append(hstack(panels))
    import cv2
    legend = np.full((40, rows[0].shape[1], 3), 255, np.uint8)
    for k, text in enumerate(("left: initial viewpoint, right: final; visible = the target's true visible fraction",
                              "green: the target's detection and score; yellow: other detections; white: target's full box")):
        cv2.putText(legend, text, (5, 15 + 18 * k), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    return write_png(path, vstack([legend, *rows]))

