"""ACT policy: config, network shapes, loss, temporal ensemble, training, checkpoints, planner.

Synthetic episodes (tiny images, a few steps) are written with dataset.write_episode into
tmp_path; the network is shrunk by TINY so that the whole file runs in seconds on 2 cores.
"""
from __future__ import annotations

import argparse
import json
import math
import pickle

import numpy as np
import pytest
import torch

from harvest_view_planning import CONFIG_DIR
from harvest_view_planning.act.config import ACTConfig
from harvest_view_planning.act.ensembler import TemporalEnsembler
from harvest_view_planning.act.model import ACT
from harvest_view_planning.act.policy import (FORMAT_VERSION, ACTPolicy, ActPlanner, CheckpointError,
                                              ObservationError, act_loss, compute_stats, load_checkpoint,
                                              preprocess_rgbd, save_checkpoint)
from harvest_view_planning.act.train import ChunkDataset, lr_factor, run_train_command, train
from harvest_view_planning.world.config import load_config
from harvest_view_planning.episodes.dataset import load_dataset, write_episode
from harvest_view_planning.episodes.episode import Episode, Observation
from harvest_view_planning.errors import ConfigError, HvpError
from harvest_view_planning.common.geometry import make_transform, so3_exp
from harvest_view_planning.arm.motion import delta_pose

torch.set_num_threads(1)  # robust when the 2 cores are shared (OpenMP oversubscription is very slow)

W, H = 64, 48
TINY = dict(image_width=W, image_height=H, backbone_width=4, hidden_dim=32, n_heads=2, n_encoder_layers=1,
            n_decoder_layers=1, n_vae_encoder_layers=1, feedforward_dim=64, latent_dim=8, dropout=0.0,
            batch_size=16, lr=1e-3, lr_backbone=1e-3, val_every=5)


def tiny(**kw) -> ACTConfig:
    return ACTConfig(**{**TINY, **kw})


def make_episode(length: int, seed: int, success: bool = True, width: int = W, height: int = H) -> Episode:
    """A camera sweeping sideways and turning, speed varying; each frame shows a bright block
    whose place follows the step, so every sample is distinguishable."""
    rng = np.random.default_rng(seed)
    t = np.arange(length)
    speed = 0.004 + 0.004 * np.sin(np.pi * t / max(length - 1, 1))
    pos = np.stack([np.cumsum(speed), 0.002 * np.sin(t + seed), 0.001 * t * (seed % 3)], axis=1)
    rot = np.stack([0.01 * np.cos(t), 0.02 * t * (1 + seed % 2), np.zeros(length)], axis=1)
    poses = np.array([make_transform(so3_exp(r), p) for p, r in zip(pos, rot)])
    dps = np.zeros((length, 6))
    for i in range(1, length):
        dps[i] = delta_pose(poses[i - 1], poses[i])
    rgb = np.full((length, height, width, 3), 40 + 20 * (seed % 5), np.uint8)
    depth = np.full((length, height, width), 0.8, np.float32)
    for i in range(length):
        x0 = (i * width) // (length + 1)
        rgb[i, :, x0:x0 + width // 8] = (250, 60 * (seed % 4), 30)
        depth[i, :, x0:x0 + width // 8] = 0.4 + 0.01 * i
    depth[:, :2, :2] = np.nan
    meta = {"seed": seed, "crop": "pepper", "success": success, "control_rate_hz": 10.0,
            "image_width": width, "image_height": height}
    return Episode(metadata=meta, rgb=rgb, depth=depth, delta_pose=dps, camera_pose=poses,
                   joints=np.zeros((length, 6)), command=np.zeros((length, 6)), action_ok=np.ones(length, bool),
                   visible_fraction=np.linspace(0.2, 1.0, length), ideal_view=t == length - 1,
                   time_s=0.1 * t)


def write_dataset(folder, lengths, failed=()):
    for i, n in enumerate(lengths):
        write_episode(folder / f"episode_{i:04d}.hdf5", make_episode(n, seed=i, success=i not in failed))
    return folder


def obs_of(ep: Episode, i: int) -> Observation:
    return Observation(ep.rgb[i], ep.depth[i], ep.delta_pose[i], i, 0.1 * i)


@pytest.fixture(scope="module")
def data3(tmp_path_factory):
    """Three successful episodes of different lengths and a failed one."""
    return write_dataset(tmp_path_factory.mktemp("data3"), [6, 9, 7, 5], failed=(3,))


@pytest.fixture(scope="module")
def tiny_policy():
    torch.manual_seed(0)
    stats = compute_stats(np.random.default_rng(0).normal(0, 0.01, (50, 6)),
                          np.random.default_rng(1).normal(0, 0.05, (50, 6)))
    return ACTPolicy(tiny(), stats).eval()


# --------------------------------------------------------------------------- config
def test_config_defaults_are_the_papers_and_match_the_yaml():
    cfg = ACTConfig()
    assert (cfg.chunk_size, cfg.kl_weight, cfg.ensemble_decay) == (5, 10.0, 0.01)
    assert cfg.temporal_ensemble is False  # the paper ensembles; measured worse here (docs/BENCHMARKS.md)
    assert (cfg.latent_dim, cfg.image_width, cfg.image_height, cfg.image_channels) == (32, 128, 96, 4)
    assert (cfg.backbone_width, cfg.max_depth_m) == (16, 3.0)
    assert load_config(ACTConfig, CONFIG_DIR / "act.yaml") == cfg


@pytest.mark.parametrize("change, words", [
    ({"chunk_size": 0}, ["chunk_size", "0"]),
    ({"kl_weight": -1.0}, ["kl_weight", "-1.0"]),
    ({"hidden_dim": 30, "n_heads": 4}, ["hidden_dim", "30", "n_heads"]),
    ({"val_fraction": 1.0}, ["val_fraction", "1.0"]),
    ({"image_channels": 3}, ["image_channels", "3"]),
    ({"temporal_ensemble": "yes"}, ["temporal_ensemble", "yes"]),
    ({"ema_decay": 1.0}, ["ema_decay", "1.0"]),
    ({"ema_decay": -0.1}, ["ema_decay", "-0.1"]),
])
def test_config_rejects_bad_values_by_name(change, words):
    with pytest.raises(ConfigError) as err:
        ACTConfig(**change)
    assert all(w in str(err.value) for w in words)


def test_config_from_yaml_refuses_unknown_keys():
    with pytest.raises(ConfigError, match="chunk_sise"):
        load_config(ACTConfig, {"chunk_sise": 5})


# --------------------------------------------------------------------------- samples and network
def test_chunks_are_zero_padded_and_masked_past_the_episode_end(tmp_path):
    episodes = load_dataset(write_dataset(tmp_path, [3, 7]))
    data = ChunkDataset(episodes, tiny())
    assert len(data) == 10
    assert data.action.shape == (10, 5, 6) and data.is_pad.shape == (10, 5) and data.images.shape == (10, H, W, 4)
    # episode 0 (3 steps): t=0 -> 3 real, t=2 -> 1 real
    assert data.is_pad[0].tolist() == [False, False, False, True, True]
    assert data.is_pad[2].tolist() == [False, True, True, True, True]
    assert np.all(data.action[2, 1:] == 0)
    np.testing.assert_array_equal(data.action[0, :3], episodes[0].action[:3])
    # episode 1 (7 steps) starts at row 3: t=2 -> full chunk, t=6 -> last action only
    np.testing.assert_array_equal(data.action[3 + 2], episodes[1].action[2:7])
    assert not data.is_pad[3 + 2].any() and data.is_pad[3 + 6].sum() == 4
    batch = data.batch(np.array([0, 9]))
    assert batch["image"].shape == (2, 4, H, W) and batch["image"].dtype == torch.float32
    assert batch["delta_pose"].shape == (2, 6) and batch["action"].shape == (2, 5, 6)
    assert batch["action_is_pad"].dtype == torch.bool
    assert float(batch["image"].min()) >= 0.0 and float(batch["image"].max()) <= 1.0


def test_network_shapes_and_padded_actions_are_not_attended():
    torch.manual_seed(0)
    cfg = tiny()
    model = ACT(cfg).eval()
    image, dp = torch.rand(3, 4, H, W), torch.randn(3, 6)  # (B, 4, H, W), (B, 6)
    actions = torch.randn(3, 5, 6)  # (B, k, 6)
    is_pad = torch.tensor([[0, 0, 0, 0, 0], [0, 0, 1, 1, 1], [0, 1, 1, 1, 1]], dtype=torch.bool)
    with torch.no_grad():
        pred, mu, logvar, done = model.forward_train(image, dp, actions, is_pad)
        assert done is None  # no done head by default
        assert pred.shape == (3, 5, 6) and mu.shape == (3, 8) and logvar.shape == (3, 8)
        assert model.forward_inference(image, dp).shape == (3, 5, 6)
        junk = actions.clone()
        junk[is_pad] = 1e3
        mu2, logvar2 = model.encode_latent(dp, junk, is_pad)
    torch.testing.assert_close(mu2, mu)
    torch.testing.assert_close(logvar2, logvar)


def test_every_decoder_layer_is_used():
    torch.manual_seed(0)
    model = ACT(tiny(n_decoder_layers=3)).eval()
    image, dp = torch.rand(1, 4, H, W), torch.zeros(1, 6)
    with torch.no_grad():
        before = model.forward_inference(image, dp)
        for p in model.decoder.layers[-1].parameters():
            p.add_(0.5)
        after = model.forward_inference(image, dp)
    assert not torch.allclose(before, after)


@pytest.mark.parametrize("height, width", [(96, 128), (48, 64), (50, 70)])
def test_a_stride_16_backbone_gives_four_times_the_image_tokens(height, width):
    from harvest_view_planning.act.model import ResNetBackbone, feature_map_size
    for stride in (32, 16):
        fmap = ResNetBackbone(4, 4, stride).eval()(torch.rand(1, 4, height, width))
        assert tuple(fmap.shape[-2:]) == feature_map_size(height, width, stride)
    h32, w32 = feature_map_size(96, 128, 32)
    assert (h32, w32) == (3, 4) and feature_map_size(96, 128, 16) == (2 * h32, 2 * w32)
    model = ACT(tiny(backbone_stride=16, done_head=True, done_head_input="grid", image_height=height,
                     image_width=width)).eval()
    with torch.no_grad():
        pred, done = model.forward_inference_with_done(torch.rand(2, 4, height, width), torch.zeros(2, 6))
    assert pred.shape == (2, 5, 6) and done.shape == (2,)
    with pytest.raises(ConfigError, match="backbone_stride"):
        ACTConfig(backbone_stride=8)


def test_default_model_is_a_few_mb():
    model = ACT(ACTConfig())
    n = sum(p.numel() for p in model.parameters())
    assert 0.5e6 < n < 3e6  # float32: 2..12 MB; torchvision's resnet18 trunk alone is 11 M


# --------------------------------------------------------------------------- loss
def test_loss_on_a_hand_computed_case():
    pred = torch.tensor([[[1.0, 2.0], [3.0, 4.0], [9.0, 9.0]]])  # (1, k=3, 2)
    target = torch.tensor([[[0.0, 2.5], [3.0, 2.0], [0.0, 0.0]]])
    is_pad = torch.tensor([[False, False, True]])
    mu = torch.tensor([[1.0, 0.0]])
    logvar = torch.tensor([[0.0, math.log(2.0)]])
    loss, parts = act_loss(pred, target, is_pad, mu, logvar, kl_weight=10.0)
    l1 = (1.0 + 0.5 + 0.0 + 2.0) / 4  # the padded step is ignored
    kl = -0.5 * ((1 + 0 - 1 - 1) + (1 + math.log(2.0) - 0 - 2))  # = 1 - ln(2) / 2
    assert parts["l1"] == pytest.approx(l1)
    assert parts["kl"] == pytest.approx(kl) and kl == pytest.approx(1 - math.log(2) / 2)
    assert float(loss) == pytest.approx(l1 + 10 * kl) and parts["loss"] == pytest.approx(l1 + 10 * kl)
    _, zero = act_loss(target, target, is_pad, torch.zeros(1, 2), torch.zeros(1, 2), 10.0)
    assert zero["loss"] == 0.0


def test_the_visible_fraction_loss_is_a_soft_cross_entropy_over_known_fractions():
    pred, target, is_pad = torch.zeros(3, 1, 2), torch.zeros(3, 1, 2), torch.zeros(3, 1, dtype=torch.bool)
    z = torch.zeros(3, 2)
    logit = torch.tensor([0.0, 2.0, 5.0])
    seen = torch.tensor([0.5, 0.9, float("nan")])  # the third sample's fraction is unknown
    loss, parts = act_loss(pred, target, is_pad, z, z, 10.0, visible_logit=logit, visible_target=seen,
                           visible_weight=2.0)
    def soft(x, y):  # -(y log s(x) + (1 - y) log(1 - s(x)))
        sx = 1 / (1 + math.exp(-x))
        return -(y * math.log(sx) + (1 - y) * math.log(1 - sx))
    expected = (soft(0.0, 0.5) + soft(2.0, 0.9)) / 2
    assert parts["visible"] == pytest.approx(expected, rel=1e-5) and float(loss) == pytest.approx(2 * expected, rel=1e-5)


def test_a_visible_fraction_head_trains_on_the_datasets_fractions_and_stays_out_of_inference(tmp_path):
    episodes = load_dataset(write_dataset(tmp_path, [4, 6]))
    cfg = tiny(visible_weight=1.0, done_head=True)
    data = ChunkDataset(episodes, cfg)
    np.testing.assert_allclose(data.visible[:4], np.linspace(0.2, 1.0, 4), rtol=1e-6)
    torch.manual_seed(0)
    stats = compute_stats(np.concatenate([e.delta_pose for e in episodes]), np.concatenate([e.action for e in episodes]))
    policy = ACTPolicy(cfg, stats)
    loss, parts = policy(data.batch(np.arange(len(data))))
    assert "visible" in parts and parts["loss"] > parts["l1"]
    loss.backward()
    assert policy.model.visible_head[0].weight.grad.abs().sum() > 0  # the head is trained ...
    plain = ACTPolicy(tiny(done_head=True), stats)
    plain.model.load_state_dict({k: v for k, v in policy.model.state_dict().items() if not k.startswith("visible_head.")})
    image, dp = data.batch(np.arange(2))["image"], torch.zeros(2, 6)
    policy.eval(), plain.eval()
    for a, b in zip(policy.predict_with_done(image, dp), plain.predict_with_done(image, dp)):
        torch.testing.assert_close(a, b)  # ... and changes nothing the planner sees


def test_policy_loss_ignores_padded_targets_and_sums_its_parts(tiny_policy, tmp_path):
    data = ChunkDataset(load_dataset(write_dataset(tmp_path, [3, 4])), tiny_policy.config)
    batch = data.batch(np.arange(len(data)))
    torch.manual_seed(5)
    loss, parts = tiny_policy(batch)
    junk = dict(batch, action=batch["action"].clone())
    junk["action"][batch["action_is_pad"]] = 123.0
    torch.manual_seed(5)
    loss2, _ = tiny_policy(junk)
    assert loss2.item() == pytest.approx(loss.item())
    assert parts["loss"] == pytest.approx(parts["l1"] + 10.0 * parts["kl"], rel=1e-5)
    assert parts["kl"] > 0


# --------------------------------------------------------------------------- ensemble
@pytest.mark.parametrize("k, m", [(5, 0.01), (3, 0.5), (1, 0.01), (4, 0.0)])
def test_ensemble_equals_the_papers_weighted_sum(k, m):
    rng = np.random.default_rng(k)
    steps = 12
    chunks = rng.normal(size=(steps, k, 6))  # chunks[s][j]: the action for step s + j, predicted at s
    ens = TemporalEnsembler(k, m)
    for rep in range(2):  # a second episode after reset starts afresh
        ens.reset()
        for t in range(steps):
            got = ens.update(chunks[t])
            n = min(k, t + 1)
            w = np.exp(-m * np.arange(n))
            expected = sum(w[i] * chunks[t - i][i] for i in range(n)) / w.sum()
            np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-12)
            assert ens.n_predictions == n


def test_ensemble_keeps_zero_actions_and_can_be_switched_off():
    ens = TemporalEnsembler(3, 0.01)
    ones, zeros = np.ones((3, 6)), np.zeros((3, 6))
    ens.update(ones)
    w = np.exp(-0.01 * np.arange(2))
    np.testing.assert_allclose(ens.update(zeros), (w[0] * 0 + w[1] * 1) / w.sum() * np.ones(6))  # zero counts
    ens.update(zeros)
    np.testing.assert_array_equal(ens.update(zeros), np.zeros(6))  # hold still is a real action
    off = TemporalEnsembler(3, 0.01, enabled=False)
    chunk = np.arange(18.0).reshape(3, 6)
    off.update(ones)
    np.testing.assert_array_equal(off.update(chunk), chunk[0])
    with pytest.raises(ValueError, match=r"\(3, D\)"):
        ens.update(np.zeros((4, 6)))


# --------------------------------------------------------------------------- preprocessing
def test_preprocessing_scales_and_clips():
    cfg = tiny()
    rgb = np.full((H, W, 3), 255, np.uint8)
    rgb[0, 0] = (0, 51, 255)
    depth = np.full((H, W), 1.5, np.float32)
    depth[0, 0], depth[0, 1], depth[0, 2] = np.nan, 7.0, np.inf
    x = preprocess_rgbd(rgb, depth, cfg)
    assert x.shape == (4, H, W) and x.dtype == np.float32
    np.testing.assert_allclose(x[:3, 0, 0], [0.0, 0.2, 1.0], atol=1e-6)
    assert x[3, 0, 0] == 0.0 and x[3, 0, 1] == 1.0 and x[3, 0, 2] == 0.0  # no return 0, beyond range 1
    assert x[3, 5, 5] == pytest.approx(0.5)


def test_same_aspect_is_resized_other_aspect_is_a_clear_error(tiny_policy):
    cfg = tiny_policy.config
    big = preprocess_rgbd(np.full((2 * H, 2 * W, 3), 100, np.uint8), np.full((2 * H, 2 * W), 1.2, np.float32), cfg)
    assert big.shape == (4, H, W) and big[3].max() == pytest.approx(0.4)
    with pytest.raises(ObservationError) as err:
        tiny_policy.select_action(np.zeros((H, H, 3), np.uint8), np.zeros((H, H), np.float32), np.zeros(6))
    assert f"{H}x{H}" in str(err.value) and f"{W}x{H}" in str(err.value) and isinstance(err.value, HvpError)
    with pytest.raises(ObservationError, match="delta_pose"):
        tiny_policy.select_action(np.zeros((H, W, 3), np.uint8), np.zeros((H, W), np.float32), np.zeros(5))


def test_training_refuses_a_dataset_of_another_aspect(tmp_path):
    write_episode(tmp_path / "episode_0000.hdf5", make_episode(4, 0, width=40, height=40))
    with pytest.raises(ConfigError, match="40x40"):
        train(tmp_path, tmp_path / "run", tiny(), steps=1, progress=False)


def test_a_dataset_of_the_same_aspect_is_resized_frame_by_frame_as_the_policy_resizes_what_it_sees(tmp_path):
    from harvest_view_planning.common.images import resize_rgbd
    write_episode(tmp_path / "episode_0000.hdf5", make_episode(4, 0, width=2 * W, height=2 * H))
    (ep,) = load_dataset(tmp_path)
    chunks = ChunkDataset([ep], tiny())
    assert ep.images.shape == (4, 2 * H, 2 * W, 4) and chunks.images.shape == (4, H, W, 4)
    for i, im in enumerate(ep.images):
        rgb, depth = resize_rgbd(im[..., :3].copy(), im[..., 3].copy(), W, H)
        assert np.array_equal(chunks.images[i, ..., :3], rgb) and np.array_equal(chunks.images[i, ..., 3], depth)


def test_a_previous_frame_policy_sees_at_each_step_the_frames_training_stacked(tmp_path):
    # previous_frame: the network reads this frame and the one before (this one again at an
    # episode's first step); select_action must stack what ChunkDataset stacks, or the policy
    # meets other inputs at inference than in training.
    torch.manual_seed(0)
    episodes = load_dataset(write_dataset(tmp_path, [4, 5]))
    cfg = tiny(previous_frame=True, temporal_ensemble=False)
    data = ChunkDataset(episodes, cfg)
    assert data.previous.tolist() == [0, 0, 1, 2, 4, 4, 5, 6, 7]
    batch = data.batch(np.arange(len(data)))
    assert batch["image"].shape == (9, 8, H, W)
    assert torch.equal(batch["image"][6, 4:], batch["image"][5, :4])  # row 6's previous frame is row 5's
    assert torch.equal(batch["image"][4, 4:], batch["image"][4, :4])  # an episode's first step: itself
    assert not torch.equal(batch["image"][6, 4:], batch["image"][6, :4])
    stats = compute_stats(data.delta_pose, data.action.reshape(-1, 6))
    policy = ACTPolicy(cfg, stats).eval()
    chunk = policy.predict_action_chunk(batch["image"], batch["delta_pose"])[:, 0].numpy()  # (9, 6)
    rows = iter(range(len(data)))
    for ep in episodes:
        policy.reset()  # the previous episode's last frame must not be this one's "before"
        for i in range(ep.length):
            im = ep.images[i]  # as recorded: RGB 0..255, depth in mm
            got = policy.select_action(im[..., :3].astype(np.uint8), im[..., 3] * 1e-3, ep.delta_pose[i])
            np.testing.assert_allclose(got, chunk[next(rows)], atol=1e-5)
    with pytest.raises(ConfigError, match="previous_frame"):
        tiny(previous_frame=True, done_head=True, done_head_input="own")


def test_the_frames_of_one_sample_are_shifted_and_jittered_alike():
    from harvest_view_planning.act.train import augment_images
    cfg = tiny(augment_shift_px=4, augment_colour=0.2, augment_depth_noise_m=0.0)
    x = np.random.default_rng(0).uniform(0.1, 0.9, (3, 4, H, W)).astype(np.float32)
    two = augment_images(np.concatenate([x, x], axis=1), cfg, np.random.default_rng(1))
    assert two.shape == (3, 8, H, W)
    np.testing.assert_array_equal(two[:, :4], two[:, 4:])
    assert not np.array_equal(two[:, :4], x)
    # one frame: the same draws as before frames could be stacked, so older recipes train alike
    one = augment_images(x, cfg, np.random.default_rng(1))
    np.testing.assert_array_equal(one, two[:, :4])


# --------------------------------------------------------------------------- training
def test_overfits_two_short_episodes(tmp_path):
    data = write_dataset(tmp_path / "data", [6, 8])
    m = train(data, tmp_path / "run", tiny(val_fraction=0.0, steps=250, lr=2e-3, lr_backbone=2e-3),
              progress=False)
    first = m["history"]["train"][0]
    assert m["episodes"] == {"loaded": 2, "successful": 2, "train": 2, "val": 0}
    assert first["l1"] > 0.5
    assert m["final_train"]["l1"] < 0.1 and m["final_train"]["loss"] < 0.2
    for name in ("policy.pt", "loss.png", "metrics.json"):
        assert (tmp_path / "run" / name).is_file()
    assert json.loads((tmp_path / "run" / "metrics.json").read_text())["steps"] == 250
    # the deployed path (z = 0, eval mode, ensemble off) reproduces the demonstrations closely
    policy = load_checkpoint(tmp_path / "run" / "policy.pt")
    episodes = load_dataset(data)
    chunks = ChunkDataset(episodes, policy.config)
    pred = policy.predict_action_chunk(chunks.batch(np.arange(len(chunks)))["image"],
                                       torch.from_numpy(chunks.delta_pose)).numpy()
    err = np.abs(pred - chunks.action)[~chunks.is_pad]
    assert err.mean() < 0.2 * np.abs(chunks.action[~chunks.is_pad]).mean()


def test_training_is_deterministic_for_a_seed_and_splits_by_episode(data3, tmp_path):
    cfg = tiny(val_fraction=0.34, steps=8, val_every=4, dropout=0.1)
    a = train(data3, tmp_path / "a", cfg, seed=3, progress=False)
    b = train(data3, tmp_path / "b", cfg, seed=3, progress=False)
    c = train(data3, tmp_path / "c", cfg, seed=4, progress=False)
    assert a["episodes"] == {"loaded": 4, "successful": 3, "train": 2, "val": 1}
    assert not set(a["train_episodes"]) & set(a["val_episodes"])
    assert "episode_0003.hdf5" not in a["train_episodes"] + a["val_episodes"]  # the failed one
    extra = load_checkpoint(tmp_path / "a" / "policy.pt").extra
    assert sorted(extra["train_seeds"] + extra["val_seeds"]) == [0, 1, 2] and extra["step"] == a["best_step"]
    assert a["history"] == b["history"] and a["best_val_loss"] == b["best_val_loss"]
    sa = torch.load(tmp_path / "a" / "policy.pt", weights_only=True)["state_dict"]
    sb = torch.load(tmp_path / "b" / "policy.pt", weights_only=True)["state_dict"]
    assert all(torch.equal(sa[k], sb[k]) for k in sa)
    assert a["history"] != c["history"]
    assert len(a["history"]["val"]) == 2 and a["best_step"] in (4, 8)


def test_a_cosine_schedule_anneals_the_learning_rate_to_its_final_fraction():
    steps = [lr_factor(tiny(steps=5, lr_schedule="cosine", lr_final_fraction=0.1), k) for k in range(1, 6)]
    assert steps[0] == 1.0 and steps[-1] == pytest.approx(0.1) and steps[2] == pytest.approx(0.55)
    assert all(a > b for a, b in zip(steps[:-1], steps[1:]))
    assert {lr_factor(tiny(steps=5), k) for k in range(1, 6)} == {1.0}  # constant: the recipes so far
    for bad in (dict(lr_schedule="linear"), dict(lr_final_fraction=1.5), dict(lr_final_fraction=float("nan"))):
        with pytest.raises(ConfigError, match="lr_"):
            tiny(**bad)


def test_training_follows_the_schedule(data3, tmp_path):
    # Annealed to zero at step 2, the second step moves no weight: the parameters are those of
    # one step at the full rate (buffers aside: batch-norm statistics still see the batch).
    cos = train(data3, tmp_path / "cos", tiny(val_fraction=0.0, steps=2, lr_schedule="cosine"), seed=5, progress=False)
    train(data3, tmp_path / "one", tiny(val_fraction=0.0, steps=1), seed=5, progress=False)
    assert [e["lr"] for e in cos["history"]["train"]] == [tiny().lr, 0.0]
    a, b = (load_checkpoint(tmp_path / run / "policy.pt").model for run in ("cos", "one"))
    params = dict(b.named_parameters())
    assert all(torch.equal(p, params[name]) for name, p in a.named_parameters())
    train(data3, tmp_path / "two", tiny(val_fraction=0.0, steps=2), seed=5, progress=False)  # the control
    c = dict(load_checkpoint(tmp_path / "two" / "policy.pt").model.named_parameters())
    assert not all(torch.equal(p, c[name]) for name, p in a.named_parameters())


def test_the_checkpoint_holds_the_moving_average_of_the_weights_and_the_trained_statistics(data3, tmp_path):
    # Averaging consumes no random draw, so the weights it averages are those of plain runs of 1
    # and 2 steps, and the first are the initialisation train() builds for the seed.
    from harvest_view_planning.act.train import _deterministic
    cfg = tiny(val_fraction=0.0, steps=2)
    train(data3, tmp_path / "ema", cfg.replace(ema_decay=0.2), seed=5, progress=False)
    for n in (1, 2):
        train(data3, tmp_path / f"plain{n}", cfg.replace(steps=n), seed=5, progress=False)
    p1, p2, got = (torch.load(tmp_path / run / "policy.pt", weights_only=True) for run in ("plain1", "plain2", "ema"))
    stats = load_checkpoint(tmp_path / "plain1" / "policy.pt").get_stats()  # (loading builds a policy: not seeded)
    with _deterministic():
        torch.manual_seed(5)
        w0 = ACTPolicy(cfg, stats).model.state_dict()
    w1, w2, avg = p1["state_dict"], p2["state_dict"], got["state_dict"]
    d1, d2 = 2 / 11, 0.2  # min(decay, (1 + step) / (10 + step)) at steps 1 and 2
    averaged = [k for k in avg if avg[k].dtype.is_floating_point]
    assert any(k.endswith(".running_var") for k in averaged) and len(averaged) > 50
    for k in averaged:
        expected = d2 * (d1 * w0[k] + (1 - d1) * w1[k]) + (1 - d2) * w2[k]
        assert torch.allclose(avg[k], expected, rtol=1e-5, atol=1e-7), k
    assert not all(torch.allclose(avg[k], w2[k]) for k in averaged)
    for k in set(avg) - set(averaged):  # BatchNorm's batch counters: the trained ones
        assert torch.equal(avg[k], w2[k]), k
    assert all(torch.equal(got["stats"][k], p2["stats"][k]) for k in p2["stats"])  # not averaged
    assert load_checkpoint(tmp_path / "ema" / "policy.pt").config.ema_decay == 0.2
    # Beside it (with a validation split), the last step's own weights: a paired control.
    train(data3, tmp_path / "ema_v", cfg.replace(ema_decay=0.2, val_fraction=0.34), seed=5, progress=False)
    train(data3, tmp_path / "plain_v", cfg.replace(val_fraction=0.34), seed=5, progress=False)
    own, plain = (torch.load(tmp_path / run, weights_only=True)["state_dict"]
                  for run in ("ema_v/policy_last_trained.pt", "plain_v/policy_last.pt"))
    assert all(torch.equal(own[k], plain[k]) for k in plain)
    assert not (tmp_path / "plain_v" / "policy_last_trained.pt").exists()


def test_train_command_prints_one_json_object(data3, tmp_path, capsys):
    from harvest_view_planning.cli import build_parser
    parser = build_parser()  # hvp train's options, defined once
    cfg_file = tmp_path / "act.yaml"
    cfg_file.write_text("\n".join(f"{k}: {v}" for k, v in TINY.items()) + "\nval_fraction: 0.3\n")
    args = parser.parse_args(["train", "--data", str(data3), "--out", str(tmp_path / "run"), "--config", str(cfg_file),
                              "--steps", "3", "--seed", "1", "--json"])
    assert run_train_command(args) == 0
    out = capsys.readouterr().out
    assert out.count("\n") == 1
    result = json.loads(out)
    assert result["steps"] == 3 and result["seed"] == 1 and result["config"]["hidden_dim"] == 32
    assert result["checkpoint_mb"] > 0 and "history" not in result
    with pytest.raises(ConfigError, match="steps"):
        run_train_command(parser.parse_args(["train", "--data", str(data3), "--out", str(tmp_path / "x"), "--steps", "0"]))


def test_hvp_train_names_and_skips_bad_episode_files_or_refuses_with_strict(tmp_path, capsys, damaged_dataset):
    from harvest_view_planning.cli import main
    data = tmp_path / "data"
    data.mkdir()
    bad = damaged_dataset(data, lambda i: make_episode(6 + i, seed=i))
    cfg_file = tmp_path / "act.yaml"
    cfg_file.write_text("\n".join(f"{k}: {v}" for k, v in TINY.items()) + "\nval_fraction: 0.0\n")
    argv = ["train", "--data", str(data), "--config", str(cfg_file), "--steps", "2", "--device", "cpu", "--json"]
    assert main(argv + ["--out", str(tmp_path / "run")]) == 0
    out, err = capsys.readouterr()
    assert all(f"skipped: {data / name}: " in err for name in bad), err
    metrics = json.loads(out)
    assert sorted(metrics["train_episodes"]) == ["data/episode_0000.hdf5", "data/episode_0004.hdf5"]
    assert [why.split(":")[0] for why in metrics["skipped_files"]] == [str(data / name) for name in bad]
    assert main(argv + ["--out", str(tmp_path / "strict"), "--strict"]) == 1
    err = capsys.readouterr().err
    assert "refused (strict): 3 of 5 episode files are bad" in err and all(str(data / n) in err for n in bad), err
    assert not (tmp_path / "strict").exists()


# --------------------------------------------------------------------------- checkpoints and planner
def test_checkpoint_round_trip_gives_identical_actions(tiny_policy, tmp_path):
    path = save_checkpoint(tmp_path / "p.pt", tiny_policy, {"step": 7, "note": np.float32(0.5)})
    loaded = load_checkpoint(path)
    assert loaded.config == tiny_policy.config and loaded.extra == {"step": 7, "note": 0.5}
    for k, v in tiny_policy.get_stats().items():
        np.testing.assert_array_equal(loaded.get_stats()[k], v)
    ep = make_episode(8, seed=2)
    a, b = ActPlanner(tiny_policy), ActPlanner(path)
    for planner in (a, b):
        planner.reset(None, None)
    for i in range(ep.length):
        np.testing.assert_array_equal(a.act(obs_of(ep, i)), b.act(obs_of(ep, i)))


def test_planner_overrides_the_checkpoints_temporal_ensemble(tiny_policy, tmp_path):
    """off: each step runs the newest chunk's first action; on: later steps average the chunks
    that overlap them, so the two differ from the second step on."""
    path = save_checkpoint(tmp_path / "p.pt", tiny_policy)
    ep = make_episode(6, seed=3)
    newest, ensembled = ActPlanner(path, temporal_ensemble=False), ActPlanner(path, temporal_ensemble=True)
    assert (newest.config.temporal_ensemble, ensembled.config.temporal_ensemble) == (False, True)
    assert ActPlanner(path).config.temporal_ensemble == tiny_policy.config.temporal_ensemble  # None keeps it
    raw = load_checkpoint(path)
    for planner in (newest, ensembled):
        planner.reset(None, None)
    differ = 0
    for i in range(ep.length):
        o = obs_of(ep, i)
        a, b = newest.act(o), ensembled.act(o)
        image = torch.from_numpy(preprocess_rgbd(o.rgb, o.depth, raw.config))[None]
        with torch.no_grad():
            first = raw.predict_action_chunk(image, torch.from_numpy(np.asarray(o.delta_pose, np.float32))[None])[0, 0]
        np.testing.assert_allclose(a, first.numpy(), rtol=1e-5, atol=1e-6)
        differ += not np.allclose(a, b)
    assert differ >= ep.length - 2


@pytest.mark.filterwarnings("ignore:Detected pickle protocol")
def test_bad_checkpoints_raise_checkpoint_error_naming_the_file(tiny_policy, tmp_path):
    good = save_checkpoint(tmp_path / "good.pt", tiny_policy)
    raw = good.read_bytes()
    cases = {}
    cases["truncated.pt"] = raw[: len(raw) // 2]
    cases["text.pt"] = b"not a checkpoint\n"
    cases["empty.pt"] = b""
    cases["pickle.pt"] = pickle.dumps(argparse.Namespace(a=1))  # code, refused by weights_only
    for name, data in cases.items():
        (tmp_path / name).write_bytes(data)
    payload = torch.load(good, weights_only=True)
    torch.save({"state_dict": payload["state_dict"]}, tmp_path / "foreign.pt")
    torch.save({**payload, "format_version": FORMAT_VERSION + 1}, tmp_path / "version.pt")
    torch.save({**payload, "config": {**payload["config"], "hidden_dim": 64}}, tmp_path / "mismatch.pt")
    torch.save({**payload, "config": {**payload["config"], "chunk_size": -1}}, tmp_path / "badconfig.pt")
    expect = {"truncated.pt": "readable", "text.pt": "readable", "empty.pt": "readable", "pickle.pt": "readable",
              "foreign.pt": "not a harvest_view_planning ACT checkpoint", "version.pt": "format_version",
              "mismatch.pt": "do not fit", "badconfig.pt": "chunk_size", "missing.pt": "not found"}
    for name, words in expect.items():
        with pytest.raises(CheckpointError) as err:
            load_checkpoint(tmp_path / name)
        assert str(tmp_path / name) in str(err.value) and words in str(err.value), (name, str(err.value))
        assert isinstance(err.value, HvpError)


DANGEROUS_ADVICE = ("weights_only", "safe_globals", "trust")  # torch's advice runs the payload


def test_a_malicious_checkpoint_is_refused_without_advice_to_load_it_anyway(tmp_path, malicious_torch_file):
    path = tmp_path / "evil.pt"
    marker = malicious_torch_file(path, kind="whatever")
    with pytest.raises(CheckpointError) as err:
        load_checkpoint(path)
    msg = str(err.value)
    assert not marker.exists(), "the payload ran"
    assert str(path) in msg and "not a readable ACT checkpoint this package wrote" in msg, msg
    assert "open" in msg and "it was not loaded" in msg, msg  # what it asked for
    assert not any(word in msg for word in DANGEROUS_ADVICE), msg


class _NoPeeking:
    def __getattr__(self, name):
        raise AssertionError(f"the learned planner touched privileged state: {name}")


def test_planner_ignores_the_simulator_and_stops_on_small_actions(tiny_policy, tmp_path):
    ep = make_episode(10, seed=1)
    planner = ActPlanner(tiny_policy)
    assert planner.name == "act"
    planner.reset(_NoPeeking(), _NoPeeking())
    threads = torch.get_num_threads()
    twist = planner.act(obs_of(ep, 0))
    assert twist.shape == (6,) and np.all(np.isfinite(twist)) and not planner.done()
    assert torch.get_num_threads() == threads  # one thread inside act(), restored after
    # a policy whose head outputs exactly zero, mean zero: stops after stop_patience steps
    still = load_checkpoint(save_checkpoint(tmp_path / "still.pt", tiny_policy))
    with torch.no_grad():
        still.model.head[-1].weight.zero_()
        still.model.head[-1].bias.zero_()
        still.action_mean.zero_()
    planner = ActPlanner(still)
    planner.reset(_NoPeeking(), _NoPeeking())
    for i in range(still.config.stop_patience):
        assert not planner.done()
        np.testing.assert_array_equal(planner.act(obs_of(ep, i)), np.zeros(6))
    assert planner.done()
    planner.reset(None, None)
    assert not planner.done()
    # ... but not while it still moves
    with torch.no_grad():
        still.action_mean.fill_(0.05)
    for i in range(6):
        assert np.linalg.norm(planner.act(obs_of(ep, i))) > still.config.stop_threshold
    assert not planner.done()


def test_benchmark_reports_what_it_measured(tiny_policy, tmp_path):
    """What make bench's row says about the run, not how fast it was (speed is make bench's)."""
    from harvest_view_planning.act.bench import benchmark_policy_step
    threads = torch.get_num_threads()
    path = save_checkpoint(tmp_path / "p.pt", tiny_policy)
    r = benchmark_policy_step(path, n=5)
    assert torch.get_num_threads() == threads  # one thread inside, restored after
    assert (r["n"], r["threads"], r["image_size"], r["checkpoint"]) == (5, 1, f"{W}x{H}", str(path))
    assert r["parameters"] == tiny_policy.n_parameters
    assert r["checkpoint_mb"] == round(path.stat().st_size / 1e6, 3)
    assert r["policy_step_ms_p50"] <= r["policy_step_ms_p99"]
