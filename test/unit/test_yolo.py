"""Bring your own YOLO (the optional Ultralytics extra): a tiny YOLO trained from its yaml on the
simulator's labelled images runs behind the detector interface in hvp detect confidence.

``make test`` installs the extra (make yolo), so in CI this runs; without the extra it is skipped
unless HVP_REQUIRE_YOLO=1 (then its absence fails)."""
import os

import numpy as np
import pytest

from harvest_view_planning.detector.boxes import Detection
from harvest_view_planning.detector.model import DetectorError
from harvest_view_planning.detector.yolo import ultralytics_available

if not ultralytics_available():
    if os.environ.get("HVP_REQUIRE_YOLO") == "1":
        raise RuntimeError("HVP_REQUIRE_YOLO=1 but Ultralytics is not installed: make yolo")
    pytest.skip("the optional Ultralytics extra is not installed (make yolo)", allow_module_level=True)


@pytest.fixture(scope="module")
def tiny_yolo(tmp_path_factory):
    """A YOLOv8n built from its yaml (no download) and trained 3 epochs on 36 simulator images."""
    root = tmp_path_factory.mktemp("yolo")
    os.environ.setdefault("YOLO_CONFIG_DIR", str(root / "settings"))
    os.environ.setdefault("YOLO_OFFLINE", "1")
    from ultralytics import YOLO

    from harvest_view_planning.detector.data import DataSpec, generate_data
    from harvest_view_planning.detector.yolo import write_yolo_dataset
    data = generate_data(DataSpec(scenes=9, views=4), progress=False)
    yaml = write_yolo_dataset(data, root / "dataset")
    YOLO("yolov8n.yaml").train(data=str(yaml), epochs=3, imgsz=160, batch=8, plots=False, amp=False, workers=0,
                               device="cpu", project=str(root / "runs"), name="tiny", exist_ok=True, verbose=False,
                               seed=0, deterministic=True)
    return root / "runs" / "tiny" / "weights" / "last.pt", data


def test_a_yolo_file_detects_behind_the_packages_detector_interface(tiny_yolo):
    from harvest_view_planning.detector.model import open_detector
    weights, data = tiny_yolo
    det = open_detector(str(weights), yolo=True, yolo_imgsz=160)
    assert det.n_parameters > 1e6 and det.config.width == 160
    rgb = data.images[0]
    found = det.detect(rgb, min_score=0.001, max_detections=7)
    assert 0 < len(found) <= 7 and all(isinstance(d, Detection) and d.class_name == "fruit" for d in found)
    scores = [d.score for d in found]
    assert scores == sorted(scores, reverse=True) and min(scores) >= 0.001
    h, w = rgb.shape[:2]
    boxes = np.array([d.box for d in found])
    assert np.all(boxes[:, :2] >= 0) and np.all(boxes[:, 2] <= w) and np.all(boxes[:, 3] <= h)
    with pytest.raises(DetectorError, match="knows the classes"):
        open_detector(str(weights), yolo=True, yolo_classes=("leaf",))


def test_the_packages_own_loader_refuses_a_yolo_file_without_unpickling_it(tiny_yolo):
    from harvest_view_planning.detector.model import open_detector
    weights, _ = tiny_yolo
    with pytest.raises(DetectorError, match="not a detector model this package wrote"):
        open_detector(str(weights))  # no silent fall-back to Ultralytics' pickle loading
    with pytest.raises(DetectorError, match="needs its weights file"):
        open_detector(None, yolo=True)


def test_hvp_detect_confidence_runs_a_yolo(tiny_yolo, tmp_path):
    from harvest_view_planning.detector.confidence import ConfidenceSpec, run_confidence
    weights, _ = tiny_yolo
    summary = run_confidence(ConfidenceSpec(planner="expert", model=str(weights), yolo=True, yolo_imgsz=160,
                                            scenes=1, crop="pepper", out=tmp_path), progress=False)
    assert summary["detector"] == str(weights) and summary["episodes"] == 1
    assert (tmp_path / "summary.json").is_file()
