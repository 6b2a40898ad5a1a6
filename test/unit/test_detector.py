"""The fruit detector: boxes from segmentation, target matching, target encoding/decoding, data,
a tiny training run, checkpoints, and the shipped model's confidence on clear vs occluded views."""
import numpy as np
import pytest
import torch  # a requirement: a broken environment fails here rather than skipping the detector's tests

torch.set_num_threads(1)

from harvest_view_planning.world.config import SceneConfig  # noqa: E402
from harvest_view_planning.detector.boxes import (  # noqa: E402
    Detection, DetectorError, Letterbox, boxes_from_segmentation, iou, iou_matrix, match_target, nms,
    target_confidence)
from harvest_view_planning.detector.data import DataSpec, DetectorData, generate_data  # noqa: E402
from harvest_view_planning.detector.model import (  # noqa: E402
    DetectorConfig, FruitNet, decode, encode_targets, load_detector, save_detector)


def det(box, score=0.9):
    return Detection("fruit", score, np.array(box, float))


# --------------------------------------------------------------------------- boxes
def test_boxes_from_segmentation_are_tight_and_skip_tiny_bodies():
    seg = np.full((20, 30), -1, np.int32)
    seg[2:5, 3:8] = 5  # 15 pixels: rows 2..4, columns 3..7
    seg[10, 10] = 6  # one pixel
    seg[12:18, 20:30] = 7  # touches the right border
    out = boxes_from_segmentation(seg, [5, 6, 7, 8], min_pixels=10)
    assert set(out) == {5, 7}
    np.testing.assert_array_equal(out[5][0], [3, 2, 8, 5])
    assert out[5][1] == 15
    np.testing.assert_array_equal(out[7][0], [20, 12, 30, 18])
    assert 6 in boxes_from_segmentation(seg, [6], min_pixels=1)


def test_iou_and_nms():
    a, b = np.array([0, 0, 10, 10.0]), np.array([5, 0, 15, 10.0])
    assert iou(a, a) == pytest.approx(1.0)
    assert iou(a, b) == pytest.approx(50 / 150)
    assert iou(a, np.array([20, 20, 30, 30.0])) == 0.0
    np.testing.assert_allclose(iou_matrix([a, b], [a]), [[1.0], [1 / 3]])
    boxes = np.array([[0, 0, 10, 10], [1, 0, 11, 10], [30, 30, 40, 40.0]])
    assert nms(boxes, np.array([0.5, 0.9, 0.3]), 0.5).tolist() == [1, 2]


def test_match_target_takes_the_best_overlap_but_not_a_neighbour_in_front():
    target_full = np.array([10, 10, 50, 50.0])
    dets = [det([60, 60, 80, 80], 0.95), det([12, 12, 48, 48], 0.7), det([10, 10, 30, 50], 0.8)]
    i, v = match_target(dets, target_full)
    assert i == 1 and v == pytest.approx(36 * 36 / 1600)
    assert target_confidence(dets, target_full) == pytest.approx(0.7)
    # A neighbouring fruit's visible box fits detection 1 better than the target's full box does.
    neighbour = np.array([12, 12, 47, 47.0])
    assert match_target(dets, target_full, [neighbour])[0] == 2
    # Nothing overlaps enough: the target is missed and its confidence is 0.
    assert target_confidence([det([45, 45, 90, 90])], target_full) == 0.0
    assert target_confidence([], target_full) == 0.0 and target_confidence(dets, None) == 0.0


def test_letterbox_keeps_the_aspect_and_maps_boxes_back():
    lb = Letterbox.fit(640, 480, 160, 120)
    assert lb.scale == pytest.approx(0.25)
    wide = Letterbox.fit(1280, 720, 160, 120)
    assert wide.scale == pytest.approx(0.125)
    img = wide.apply(np.full((720, 1280, 3), 200, np.uint8))
    assert img.shape == (120, 160, 3) and img[:90].min() == 200 and img[90:].max() == 0  # padded below
    np.testing.assert_allclose(wide.to_image(wide.to_input([[100, 50, 300, 250]])), [[100, 50, 300, 250]])
    with pytest.raises(DetectorError):
        Letterbox.fit(0, 480, 160, 120)


# --------------------------------------------------------------------------- targets and decoding
def test_encoded_targets_decode_back_to_the_boxes_and_qualities():
    cfg = DetectorConfig()
    boxes = np.array([[20, 30, 60, 70], [100, 10, 130, 90]], np.float32)
    quality = np.array([1.0, 0.5], np.float32)
    heat, reg, mask = encode_targets(boxes, quality, cfg)
    assert heat.shape == (1, 30, 40) and reg.shape == (4, 30, 40) and mask.sum() == 2
    assert heat.max() == pytest.approx(1.0) and heat[0, int(50 / 4), int(40 / 4)] == pytest.approx(1.0)
    assert heat[0, int(50 / 4), int(115 / 4)] == pytest.approx(0.5)
    logits = torch.logit(torch.from_numpy(heat).clamp(1e-4, 1 - 1e-4))[None]
    (got, scores), = decode(logits, torch.from_numpy(reg)[None], cfg, min_score=0.1)
    assert len(got) == 2
    np.testing.assert_allclose(got, boxes, atol=1e-3)
    np.testing.assert_allclose(scores, quality, atol=1e-3)
    # Below min_score nothing is reported.
    assert len(decode(logits, torch.from_numpy(reg)[None], cfg, min_score=0.9)[0][0]) == 1


# --------------------------------------------------------------------------- data
@pytest.fixture(scope="module")
def tiny_data():
    return generate_data(DataSpec(scenes=6, views=2), progress=False)


def test_data_is_labelled_seeded_and_refuses_test_scenes(tiny_data, tmp_path):
    d = tiny_data
    assert d.images.shape == (12, 120, 160, 3) and d.images.dtype == np.uint8
    assert len(d.boxes) == d.offsets[-1] and len(d.boxes) >= 12
    assert np.all((d.quality > 0) & (d.quality <= 1)) and d.is_target.sum() <= 12
    assert set(d.crop) == {"pepper", "tomato", "apple", "orange", "lemon", "banana"}
    assert d.boxes[:, :2].min() >= 0 and d.boxes[:, 2].max() <= 160 and d.boxes[:, 3].max() <= 120
    again = generate_data(DataSpec(scenes=2, views=2), progress=False)
    np.testing.assert_array_equal(again.images, d.images[:4])
    np.testing.assert_array_equal(again.boxes, d.boxes[:again.offsets[-1]])
    loaded = DetectorData.load(d.save(tmp_path / "d.npz"))
    np.testing.assert_array_equal(loaded.quality, d.quality)
    assert list(loaded.crop) == list(d.crop)
    with pytest.raises(DetectorError, match="train scenes only"):
        DataSpec(scenes=10, seed=999_995)
    with pytest.raises(DetectorError, match="hvp detect data"):
        DetectorData.load(tmp_path / "missing.npz")


# --------------------------------------------------------------------------- training
def test_a_tiny_training_run_lowers_the_loss_and_is_deterministic(tiny_data, tmp_path):
    from harvest_view_planning.detector.train import TrainConfig, train_detector
    cfg = TrainConfig(steps=40, batch_size=8, lr=3e-3, warmup_steps=5, val_fraction=0.0, seed=1)
    m = train_detector(tiny_data, tmp_path / "a", cfg, progress=False)
    losses = [h["loss"] for h in m["history"]]
    assert np.mean(losses[-5:]) < 0.5 * np.mean(losses[:5])
    assert (tmp_path / "a" / "detector.pt").stat().st_size < 3e6
    short = TrainConfig(steps=3, batch_size=4, val_fraction=0.0, seed=1)
    a = train_detector(tiny_data, tmp_path / "b", short, progress=False)
    b = train_detector(tiny_data, tmp_path / "c", short, progress=False)
    assert [h["loss"] for h in a["history"]] == [h["loss"] for h in b["history"]]
    wa = torch.load(tmp_path / "b" / "detector.pt", weights_only=True)["state_dict"]
    wb = torch.load(tmp_path / "c" / "detector.pt", weights_only=True)["state_dict"]
    assert all(torch.equal(wa[k], wb[k]) for k in wa)


def test_checkpoints_round_trip_and_bad_files_say_how_to_train(tmp_path):
    model = FruitNet(DetectorConfig())
    path = save_detector(tmp_path / "m.pt", model, {"note": 1})
    detector = load_detector(path)
    assert detector.extra == {"note": 1} and detector.n_parameters < 1_000_000
    dets = detector.detect(np.zeros((480, 640, 3), np.uint8), min_score=0.0, max_detections=3)
    assert len(dets) <= 3 and all(0 <= d.box[0] <= d.box[2] <= 640 for d in dets)
    with pytest.raises(DetectorError, match="expected an"):
        detector.detect(np.zeros((480, 640), np.uint8))
    (tmp_path / "bad.pt").write_bytes(b"not a checkpoint")
    for bad in (tmp_path / "bad.pt", tmp_path / "missing.pt"):
        with pytest.raises(DetectorError, match="hvp detect train"):
            load_detector(bad)


def test_a_malicious_model_file_is_refused_without_advice_to_load_it_anyway(tmp_path, malicious_torch_file):
    marker = malicious_torch_file(tmp_path / "evil.pt", format="x")
    with pytest.raises(DetectorError) as err:
        load_detector(tmp_path / "evil.pt")
    msg = str(err.value)
    assert not marker.exists(), "the payload ran"
    assert "evil.pt is not a detector model this package wrote" in msg and "it was not loaded" in msg, msg
    assert not any(word in msg for word in ("weights_only", "safe_globals", "trust")), msg


# --------------------------------------------------------------------------- the shipped model
def test_the_shipped_detector_is_surer_of_a_clear_fruit_than_of_a_hidden_one(sim):
    """Test scenes (never trained on): the target seen whole from an ideal probe direction, and
    from the scene's first heavily occluded initial viewpoint."""
    from harvest_view_planning.detector.confidence import view_confidence
    from harvest_view_planning.detector.shipped import shipped_detector
    from harvest_view_planning.common.geometry import look_at
    detector = load_detector(shipped_detector())
    cam = sim.config.camera
    for seed, crop in ((1000000, "pepper"), (1000001, "orange")):
        sim.reset(seed, SceneConfig(crop=crop, occlusion="heavy"), 0)
        target = sim.world.scene.target_position
        d = sim.check.ideal_directions[0]
        clear = view_confidence(sim.world, look_at(target + 0.3 * d, target), detector, cam.width, cam.height,
                                cam.vfov_deg)
        hidden = view_confidence(sim.world, sim.viewpoints[0].pose_world, detector, cam.width, cam.height,
                                 cam.vfov_deg)
        assert clear["confidence"] > 0.6 and clear["iou"] > 0.6, (seed, clear["confidence"], clear["iou"])
        assert hidden["confidence"] < clear["confidence"] - 0.25, (seed, hidden["confidence"], clear["confidence"])


# --------------------------------------------------------------------------- report and CLI
def test_confidence_summary_per_crop_and_table():
    from harvest_view_planning.detector.confidence import markdown_table, summarise_confidence
    rows = [dict(crop=c, initial_confidence=i, final_confidence=f, initial_visible_fraction=0.1,
                 final_visible_fraction=0.9, success=s)
            for c, i, f, s in (("banana", 0.2, 0.6, True), ("banana", 0.4, 0.8, True), ("orange", 0.0, 0.9, False))]
    s = summarise_confidence(rows)
    assert list(s["per_crop"]) == ["banana", "orange"]
    b = s["per_crop"]["banana"]
    assert b["episodes"] == 2 and b["initial_confidence"] == pytest.approx(0.3) and b["final_confidence"] == pytest.approx(0.7)
    assert b["initial_detected"] == pytest.approx(0.5) and s["overall"]["success_rate"] == pytest.approx(2 / 3)
    table = markdown_table({"planner": "expert", "episodes": 3, **s})
    assert "| banana | 2 | 0.30 | 0.70 |" in table and "| orange | 1 | 0.00 | 0.90 |" in table


def test_hvp_detect_image_json(tmp_path, capsys):
    import json

    from harvest_view_planning.cli import main
    from harvest_view_planning.common.images import write_png
    rgb = np.full((240, 320, 3), 180, np.uint8)
    png = write_png(tmp_path / "grey.png", rgb)
    assert main(["detect", "image", str(png), "--out", str(tmp_path / "annotated.png"), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["width"] == 320 and out["detections"] == []  # a blank wall holds no fruit
    assert (tmp_path / "annotated.png").is_file()
    assert main(["detect", "image", str(tmp_path / "missing.png")]) == 1
    assert "no image file" in capsys.readouterr().err


def test_examples_are_one_episode_per_crop_in_turn_or_the_first_ones():
    """Only these episodes carry their images back from the workers (examples.png)."""
    from harvest_view_planning.detector.confidence import example_seeds
    from harvest_view_planning.experiments.evaluate import EvalSpec
    plan = EvalSpec(planner="expert", scenes=27, crop="all").scene_plan
    seeds = example_seeds(plan, 27, 6, one_per_crop=True)
    crops = {plan.episode(i)[0]: plan.episode(i)[1].crop for i in range(27)}
    assert len(seeds) == 6 and len({crops[s] for s in seeds}) == 6
    firsts = [s for i, s in enumerate(crops) if crops[s] not in [crops[t] for t in list(crops)[:i]]]
    assert seeds == firsts[:6]
    one = EvalSpec(planner="expert", scenes=10, crop="pepper").scene_plan
    assert example_seeds(one, 10, 3, one_per_crop=False) == [one.episode(i)[0] for i in range(3)]
