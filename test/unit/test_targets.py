"""The target head's labels (episodes/targets.py): where the target is in the camera frame, from
an episode's scene attributes, checked against the real simulator (PyBullet world, its disturbance
moving the fruit); hvp dataset annotate; and the head itself (act.target_weight)."""
from __future__ import annotations

import h5py
import numpy as np
import pytest
import torch

from harvest_view_planning.act.policy import ACTPolicy, act_loss, compute_stats
from harvest_view_planning.act.train import ChunkDataset
from harvest_view_planning.arm.robot import BASE_FRAME
from harvest_view_planning.cli import main
from harvest_view_planning.common.geometry import invert_transform
from harvest_view_planning.episodes.dataset import load_dataset, write_episode
from harvest_view_planning.episodes.episode import moving_metadata
from harvest_view_planning.episodes.targets import TargetLabelError, annotate_folder, target_labels
from harvest_view_planning.world.camera import intrinsics
from harvest_view_planning.world.config import SceneConfig
from harvest_view_planning.world.disturbance import drift_start

from test_act import make_episode, tiny  # noqa: E402 (test/unit is on sys.path)

SEED = 900_004


@pytest.fixture(scope="module")
def moved(sim):
    """The real simulator after 0.9 s of a scene whose target drifts 5 cm from 0.1 s: the episode's
    attributes, the camera in base_link, the time, and the target's centre in that camera frame
    as the world holds it."""
    cfg = SceneConfig.moving("pepper", "light", "sway+offset", 0.05, 0.1)
    res = sim.reset(SEED, cfg, viewpoint=0, wrap_viewpoint=True)
    for _ in range(int(round(0.9 / sim.config.physics_dt_s))):
        sim.step()
    t = sim.time_s - sim.episode_start_s
    t_world_base = sim.robot.fk(np.zeros(6), BASE_FRAME, base="world")
    cam_base = invert_transform(t_world_base) @ sim.camera_pose_world()
    truth = (invert_transform(sim.camera_pose_world()) @ np.append(sim.world.scene.target.position, 1.0))[:3]
    meta = {"seed": res.scene.seed, "crop": "pepper", "occlusion": "light", "scene_attempt": res.check.attempt,
            "image_width": 128, "image_height": 96, **moving_metadata(cfg)}
    return meta, cam_base, t, truth, sim.config.camera.vfov_deg


def label_to_camera(label: np.ndarray, vfov_deg: float, aspect: float) -> np.ndarray:
    tan_v = np.tan(np.radians(vfov_deg) / 2)
    z = 0.3 + 0.1 * label[2]
    return np.array([label[0] * tan_v * aspect * z, label[1] * tan_v * z, z])


def test_the_label_is_where_the_simulated_world_moved_the_target(moved):
    meta, cam_base, t, truth, vfov = moved
    label = target_labels(meta, cam_base[None], np.array([t]))[0]
    np.testing.assert_allclose(label_to_camera(label, vfov, 128 / 96), truth, atol=1e-4)
    # the image position is the pinhole projection, -1 and 1 at the image's edges
    k = intrinsics(128, 96, vfov)
    u, v = (k.k @ truth)[:2] / truth[2]
    assert label[0] == pytest.approx((u - 63.5) / 64, abs=0.02) and label[1] == pytest.approx((v - 47.5) / 48, abs=0.02)


def test_read_as_static_the_label_is_the_target_at_rest_centimetres_away(moved):
    meta, cam_base, t, truth, vfov = moved
    still = {**{k: v for k, v in meta.items() if k not in ("target_offset_m", "offset_start_s", "sway_amplitude_m")},
             "disturbance": "none"}
    label = target_labels(still, cam_base[None], np.array([t]))[0]
    assert np.linalg.norm(label_to_camera(label, vfov, 128 / 96) - truth) > 0.04  # the 5 cm drift is missed


def test_a_file_that_does_not_say_how_its_plants_moved_has_no_label_until_annotated(moved):
    meta, cam_base, t, _, _ = moved
    older = {k: v for k, v in meta.items() if k != "disturbance"}
    with pytest.raises(TargetLabelError, match="hvp dataset annotate"):
        target_labels(older, cam_base[None], np.array([t]))


def test_annotate_writes_what_collect_would_have_and_refuses_to_contradict_a_file(tmp_path):
    for i in range(3):
        ep = make_episode(5, seed=i)
        ep.metadata.update(seed=100 + i, occlusion="light")
        write_episode(tmp_path / f"episode_{i:04d}.hdf5", ep)
    summary = annotate_folder(tmp_path, "offset", 0.04, (0.2, 1.2))
    assert summary["annotated"] == 3 and not summary["refused"]
    with h5py.File(tmp_path / "episode_0001.hdf5") as f:
        assert f.attrs["disturbance"] == "offset" and f.attrs["target_offset_m"] == pytest.approx(0.04)
        assert f.attrs["offset_start_s"] == pytest.approx(drift_start(101, (0.2, 1.2)))  # its scene's draw
    assert annotate_folder(tmp_path, "offset", 0.04, (0.2, 1.2))["unchanged"] == 3
    assert main(["dataset", "annotate", str(tmp_path), "--disturbance", "none"]) == 2  # refused, named
    with h5py.File(tmp_path / "episode_0000.hdf5") as f:
        assert f.attrs["disturbance"] == "offset"  # left as it was


def test_the_target_loss_is_a_huber_loss_over_known_rows():
    pred, target, is_pad = torch.zeros(3, 1, 2), torch.zeros(3, 1, 2), torch.zeros(3, 1, dtype=torch.bool)
    z = torch.zeros(3, 2)
    where = torch.tensor([[0.5, 0.0, 0.0], [3.0, 0.0, 0.0], [9.0, 9.0, 9.0]])
    label = torch.tensor([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [float("nan")] * 3])  # the third is unknown
    loss, parts = act_loss(pred, target, is_pad, z, z, 10.0, where=where, where_target=label, target_weight=2.0)
    expected = (0.5 * 0.5 ** 2 + (3.0 - 0.5)) / 6  # smooth L1 (beta 1) over the 2 known rows x 3 columns
    assert parts["target"] == pytest.approx(expected) and float(loss) == pytest.approx(2 * expected)


def test_the_target_head_reads_the_encoder_output_and_stays_out_of_inference(tmp_path):
    for i in range(2):
        ep = make_episode(6, seed=i)
        ep.metadata.update(seed=SEED, occlusion="light", scene_attempt=0, disturbance="none")
        write_episode(tmp_path / f"episode_{i:04d}.hdf5", ep)
    episodes = load_dataset(tmp_path)
    cfg = tiny(target_weight=1.0, done_head=True)
    data = ChunkDataset(episodes, cfg)
    assert data.target.shape == (12, 3) and np.isfinite(data.target).all()
    torch.manual_seed(0)
    stats = compute_stats(np.concatenate([e.delta_pose for e in episodes]), np.concatenate([e.action for e in episodes]))
    policy = ACTPolicy(cfg, stats)
    batch = data.batch(np.arange(len(data)))
    np.testing.assert_allclose(batch["target"].numpy(), data.target / data.target_scale, rtol=1e-5)
    policy.zero_grad()
    where = policy.model.forward_train_all(batch["image"], batch["delta_pose"], torch.zeros(12, cfg.chunk_size, 6),
                                           batch["action_is_pad"])[-1]
    where.sum().backward()
    assert policy.model.encoder.layers[0].ff.net[0].weight.grad.abs().sum() > 0  # from the encoder's output
    assert policy.model.decoder.layers[0].ff.net[0].weight.grad is None  # not through the action decoder
    _, parts = policy(batch)
    assert parts["target"] > 0 and parts["loss"] > parts["l1"]
    plain = ACTPolicy(tiny(done_head=True), stats)
    plain.model.load_state_dict({k: v for k, v in policy.model.state_dict().items() if not k.startswith("target_head.")})
    image, dp = batch["image"][:2], torch.zeros(2, 6)
    policy.eval(), plain.eval()
    for a, b in zip(policy.predict_with_done(image, dp), plain.predict_with_done(image, dp)):
        torch.testing.assert_close(a, b)  # the planner sees nothing of it


def test_an_episode_without_its_scene_gives_unknown_rows(tmp_path):
    write_episode(tmp_path / "episode_0000.hdf5", make_episode(5, seed=0))  # no occlusion attribute
    data = ChunkDataset(load_dataset(tmp_path), tiny(target_weight=1.0))
    assert data.target.shape == (5, 3) and np.isnan(data.target).all()


def test_training_says_how_many_samples_the_target_head_knew_and_their_scale(tmp_path):
    from harvest_view_planning.act.train import train
    for i in range(3):
        ep = make_episode(6, seed=i)
        if i < 2:  # the third episode does not say how its plants moved
            ep.metadata.update(seed=SEED, occlusion="light", scene_attempt=0, disturbance="none")
        write_episode(tmp_path / "data" / f"episode_{i:04d}.hdf5", ep)
    metrics = train(tmp_path / "data", tmp_path / "run", tiny(target_weight=1.0, val_fraction=0.0), steps=2,
                    progress=False)
    assert metrics["target_known"] == 12 and len(metrics["target_scale"]) == 3
    assert metrics["target_unlabelled_folders"] == [str(tmp_path / "data")]
    assert all(v > 0 for v in metrics["target_scale"])
