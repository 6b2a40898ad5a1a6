"""Bring your own YOLO: an Ultralytics weights file behind the same ``detect(rgb)`` call as the
package's own detector, for detector_node (``~yolo:=true``) and ``hvp detect confidence --yolo``.

Ultralytics is an optional extra (``make yolo``; requirements-yolo.txt), AGPL-3.0, never a
dependency of this BSD-3-Clause package: nothing imports it unless a YOLO model is asked for, and
asking for one without the extra installed is a clear error. Loading a YOLO ``.pt`` file unpickles
it (Ultralytics does not load weights-only), so only opt in for files you trust; that is why the
package's own loader never falls back to Ultralytics for a file it does not recognise.

Every class the model knows counts as a fruit unless ``classes`` names the ones that do (a lab's
model may know leaves or stems too). :func:`write_yolo_dataset` writes the simulator's labelled
images (``hvp detect data``) in Ultralytics' folder layout, so a YOLO can be trained on them.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .boxes import Detection, DetectorError

INSTALL_HINT = ("Ultralytics is not installed: it is an optional extra (AGPL-3.0), installed by `make yolo` "
                "(pip install -r requirements-yolo.txt into the venv)")


def ultralytics_available() -> bool:
    import importlib.util
    return importlib.util.find_spec("ultralytics") is not None


@dataclass(frozen=True)
class YoloInput:
    """What callers read from a detector's ``config``: the network's input width and height."""

    width: int
    height: int


class YoloDetector:
    """``detect(rgb) -> [Detection]`` with an Ultralytics YOLO model (boxes in the image's pixels,
    best first); ``imgsz`` is the size Ultralytics letterboxes to."""

    def __init__(self, weights: str | Path, imgsz: int = 320, classes: tuple[str, ...] | None = None,
                 device: str = "cpu"):
        weights = Path(weights)
        if not ultralytics_available():
            raise DetectorError(INSTALL_HINT)
        if not weights.is_file():
            raise DetectorError(f"no YOLO weights at {weights}")
        from ultralytics import YOLO
        try:
            self.model = YOLO(str(weights), task="detect")
        except Exception as err:  # Ultralytics raises many kinds for a file that is not one of its models
            raise DetectorError(f"{weights} is not an Ultralytics YOLO detection model: {type(err).__name__}: {err}") from err
        names = self.model.names
        self.names = dict(names) if isinstance(names, dict) else dict(enumerate(names))
        if classes:
            unknown = sorted(set(classes) - set(self.names.values()))
            if unknown:
                raise DetectorError(f"{weights} knows the classes {sorted(self.names.values())}, not {unknown}")
            self.class_ids = [k for k, v in self.names.items() if v in classes]
        else:
            self.class_ids = None
        self.path = weights
        self.imgsz = int(imgsz)
        self.device = device
        self.config = YoloInput(self.imgsz, self.imgsz)

    @property
    def n_parameters(self) -> int:
        return int(sum(p.numel() for p in self.model.model.parameters()))

    def detect(self, rgb: np.ndarray, min_score: float = 0.1, max_detections: int = 20) -> list[Detection]:
        return self.detect_batch([rgb], min_score, max_detections)[0]

    def detect_batch(self, images: list[np.ndarray], min_score: float = 0.1,
                     max_detections: int = 20) -> list[list[Detection]]:
        for rgb in images:
            rgb = np.asarray(rgb)
            if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
                raise DetectorError(f"expected an (H, W, 3) uint8 RGB image, got {rgb.dtype} {rgb.shape}")
        # Ultralytics reads numpy images as BGR (OpenCV's order)
        bgr = [np.ascontiguousarray(np.asarray(rgb)[..., ::-1]) for rgb in images]
        results = self.model.predict(bgr, imgsz=self.imgsz, conf=float(min_score), max_det=int(max_detections),
                                     classes=self.class_ids, device=self.device, verbose=False)
        out = []
        for res in results:
            boxes = res.boxes
            xyxy = boxes.xyxy.cpu().numpy().astype(np.float32)
            scores = boxes.conf.cpu().numpy()
            cls = boxes.cls.cpu().numpy().astype(int)
            order = np.argsort(-scores)
            out.append([Detection(self.names.get(int(cls[i]), "fruit"), float(scores[i]), xyxy[i]) for i in order])
        return out


def write_yolo_dataset(data, folder: str | Path, val_fraction: float = 0.2, seed: int = 0) -> Path:
    """``data`` (a :class:`~.data.DetectorData`) as an Ultralytics dataset in ``folder``:
    images/{train,val}/N.png, labels/{train,val}/N.txt (class 0 "fruit", normalised centre and
    size), and data.yaml; returns data.yaml's path."""
    import cv2
    folder = Path(folder).resolve()
    n = len(data)
    rng = np.random.default_rng(seed)
    val = set(rng.permutation(n)[:max(1, int(round(n * val_fraction)))].tolist()) if n > 1 else set()
    h, w = data.images.shape[1:3]
    for i in range(n):
        part = "val" if i in val else "train"
        (folder / "images" / part).mkdir(parents=True, exist_ok=True)
        (folder / "labels" / part).mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(folder / "images" / part / f"{i:05d}.png"), cv2.cvtColor(data.images[i], cv2.COLOR_RGB2BGR))
        boxes, _ = data.labels(i)
        lines = [f"0 {(b[0] + b[2]) / 2 / w:.6f} {(b[1] + b[3]) / 2 / h:.6f} {(b[2] - b[0]) / w:.6f} {(b[3] - b[1]) / h:.6f}"
                 for b in boxes]
        (folder / "labels" / part / f"{i:05d}.txt").write_text("\n".join(lines) + ("\n" if lines else ""))
    yaml = folder / "data.yaml"
    yaml.write_text(f"path: {folder}\ntrain: images/train\nval: images/{'val' if val else 'train'}\nnames:\n  0: fruit\n")
    return yaml
