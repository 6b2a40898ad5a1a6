"""The honest protocol and the closed-loop tools: the validation split, input ablations, two
success figures, DART demonstrations, deeper expert goals, the done head, Δp dropout and image
augmentation, the refusal back-off."""
import time

import numpy as np
import pytest
import torch

from harvest_view_planning.episodes.ablation import BLANK_DEPTH_M, BLANK_GREY, AblatedPlanner
from harvest_view_planning.act.config import ACTConfig
from harvest_view_planning.act.policy import ACTPolicy, ActPlanner
from harvest_view_planning.act.train import augment_delta_pose, augment_images
from harvest_view_planning.experiments.collect import NoisyExpert
from harvest_view_planning.world.config import TEST_SEED_OFFSET, VAL_SEED_OFFSET, SceneConfig
from harvest_view_planning.episodes.episode import EpisodeRunner, Observation, RunnerConfig
from harvest_view_planning.errors import HvpError, SceneError
from harvest_view_planning.experiments.evaluate import EvalSpec, episode_row, evaluate
from harvest_view_planning.planners.expert import ExpertConfig, ScriptedExpert
from harvest_view_planning.arm.motion import MotionExecutor
from harvest_view_planning.world.sim import Simulator
from harvest_view_planning.world.viewpoints import scene_seed, split_of

SMALL = dict(backbone_width=4, hidden_dim=16, n_heads=2, n_encoder_layers=1, n_decoder_layers=1,
             n_vae_encoder_layers=1, feedforward_dim=32, latent_dim=4, image_width=32, image_height=24)


@pytest.fixture(scope="module")
def sim():
    s = Simulator()
    yield s
    s.close()


# --------------------------------------------------------------------------- splits
def test_the_validation_split_is_a_reserved_block_disjoint_from_train_and_test():
    assert scene_seed("val", 0) == VAL_SEED_OFFSET == 900_000
    assert split_of(VAL_SEED_OFFSET - 1) == "train" and split_of(VAL_SEED_OFFSET) == "val"
    assert split_of(TEST_SEED_OFFSET - 1) == "val" and split_of(TEST_SEED_OFFSET) == "test"
    with pytest.raises(SceneError, match="validation"):
        scene_seed("train", VAL_SEED_OFFSET)  # demonstrations can never reach the val scenes
    with pytest.raises(SceneError):
        scene_seed("val", TEST_SEED_OFFSET - VAL_SEED_OFFSET)  # nor val the test scenes


def test_evaluation_on_the_val_split_uses_val_scenes_and_refuses_train(tmp_path):
    summary = evaluate(EvalSpec(planner="random", scenes=2, max_steps=2, split="val", out=tmp_path), progress=False)
    assert summary["scenes"]["first_seed"] == VAL_SEED_OFFSET and summary["split"] == "val"
    with pytest.raises(HvpError, match="val or test"):
        EvalSpec(planner="random", split="train")


# --------------------------------------------------------------------------- ablations
class _Recorder:
    name = "rec"

    def __init__(self):
        self.seen = []

    def reset(self, sim, reset):
        self.seen = []

    def act(self, obs):
        self.seen.append(obs)
        return np.array([0.05, 0.0, 0.0, 0.0, 0.0, 0.0])

    def done(self):
        return False


@pytest.mark.parametrize("mode", ["frozen-image", "blank-image", "zero-dp"])
def test_ablations_doctor_what_the_planner_sees_and_nothing_else(sim, mode):
    inner = _Recorder()
    runner = EpisodeRunner(sim, MotionExecutor(sim.kinematics), RunnerConfig(max_steps=4, record_images=True))
    ep = runner.run(AblatedPlanner(inner, mode), TEST_SEED_OFFSET, SceneConfig(crop="pepper"), 0)
    seen = inner.seen
    assert len(seen) == 4
    live_rgb = ep.rgb[:4]
    assert not np.array_equal(live_rgb[0], live_rgb[3])  # the camera moved: the live stream changes
    if mode == "frozen-image":
        assert all(np.array_equal(o.rgb, live_rgb[0]) for o in seen)
        assert np.any(seen[2].delta_pose)  # Δp stays live
    elif mode == "blank-image":
        assert all(np.all(o.rgb == BLANK_GREY) and np.all(o.depth == BLANK_DEPTH_M) for o in seen)
    else:
        assert all(not np.any(o.delta_pose) for o in seen)
        assert np.array_equal(seen[3].rgb, live_rgb[3])
    assert np.any(ep.delta_pose[2])  # the runner's own record is untouched


class _Turning(_Recorder):
    """A planner whose twist changes every step (so that repeating the first one shows)."""

    def act(self, obs):
        self.seen.append(obs)
        return np.array([0.02 * len(self.seen), 0.0, 0.0, 0.0, 0.1, 0.0])

    def done(self):
        return len(self.seen) >= 2  # it would stop at its second step


def test_first_action_asks_the_planner_once_and_sends_its_first_twist_to_the_end(sim):
    inner = _Turning()
    runner = EpisodeRunner(sim, MotionExecutor(sim.kinematics), RunnerConfig(max_steps=5, record_images=True))
    ablated = AblatedPlanner(inner, "first-action")
    ep = runner.run(ablated, TEST_SEED_OFFSET, SceneConfig(crop="pepper"), 0)
    assert len(inner.seen) == 1 and ep.length == 6  # asked once; its own stop never ends the episode (5 steps + the last view)
    np.testing.assert_allclose(ep.command[:5], np.tile([0.02, 0.0, 0.0, 0.0, 0.1, 0.0], (5, 1)))
    assert np.any(ep.delta_pose[3])  # the camera went on moving
    runner.run(ablated, TEST_SEED_OFFSET + 1, SceneConfig(crop="pepper"), 1)
    assert len(inner.seen) == 1  # a new episode asks afresh (the inner planner was reset: seen cleared)


def test_an_unknown_ablation_is_refused():
    with pytest.raises(HvpError, match="unknown ablation"):
        AblatedPlanner(_Recorder(), "shuffled")


# --------------------------------------------------------------------------- two success figures
class _StopAfter:
    """Moves forward for ``n`` steps, then declares itself done."""

    name = "stopper"

    def __init__(self, n):
        self.n, self.k = n, 0

    def reset(self, sim, reset):
        self.k = 0

    def act(self, obs):
        self.k += 1
        return np.zeros(6) if self.k > self.n else np.array([0.0, 0.0, 0.02, 0.0, 0.0, 0.0])

    def done(self):
        return self.k > self.n


def test_a_planner_stop_ends_the_episode_and_is_judged_on_the_view_it_stopped_in(sim):
    runner = EpisodeRunner(sim, MotionExecutor(sim.kinematics), RunnerConfig(max_steps=20, stop_on_success=False))
    ep = runner.run(_StopAfter(3), TEST_SEED_OFFSET, SceneConfig(crop="pepper", occlusion="heavy"), 0)
    m = ep.metadata
    assert m["stopped"] and m["stop_step"] == 3 and m["steps"] == 4
    assert m["stopped_at_ideal"] == bool(ep.ideal_view[-1]) and not m["stopped_at_ideal"]  # still occluded
    assert m["time_to_stop_s"] == pytest.approx(0.3)


class _Slow(_StopAfter):
    """_StopAfter that spends ``cpu_s`` of its own CPU time on every step."""

    name = "slow"

    def __init__(self, n, cpu_s):
        super().__init__(n)
        self.cpu_s = cpu_s

    def act(self, obs):
        c0 = time.thread_time()
        while time.thread_time() - c0 < self.cpu_s:
            pass
        return super().act(obs)


def test_a_planners_thinking_beyond_the_period_is_added_to_its_times_and_recorded(sim):
    runner = EpisodeRunner(sim, MotionExecutor(sim.kinematics), RunnerConfig(max_steps=20, stop_on_success=False))
    cfg = SceneConfig(crop="pepper", occlusion="heavy")
    quick = runner.run(_StopAfter(3), TEST_SEED_OFFSET, cfg, 0).metadata
    slow_episode = runner.run(_Slow(3, 0.15), TEST_SEED_OFFSET, cfg, 0)
    slow = slow_episode.metadata
    assert quick["compute_overflow_s"] == 0.0 and quick["time_to_stop_s"] == pytest.approx(0.3)
    assert slow["stop_step"] == 3 and slow["compute_overflow_s"] >= 3 * 0.05  # three steps before the stop
    assert slow["time_to_stop_s"] == pytest.approx(0.3 + slow["compute_overflow_s"])
    assert episode_row(slow_episode)["compute_overflow_s"] == slow["compute_overflow_s"]  # in episodes.csv


def test_running_on_after_the_first_ideal_view_keeps_the_reached_figure(sim):
    seed, cfg = TEST_SEED_OFFSET + 1, SceneConfig(crop="pepper", occlusion="medium")
    ends = EpisodeRunner(sim, MotionExecutor(sim.kinematics), RunnerConfig()).run(ScriptedExpert(), seed, cfg, 1)
    runs_on = EpisodeRunner(sim, MotionExecutor(sim.kinematics), RunnerConfig(stop_on_success=False)).run(
        ScriptedExpert(), seed, cfg, 1)
    assert ends.metadata["success_step"] == runs_on.metadata["success_step"] >= 0
    assert not ends.metadata["stopped"]  # ended by the ground truth, not by the planner
    assert runs_on.metadata["stopped_at_ideal"] and runs_on.metadata["stop_step"] >= runs_on.metadata["success_step"]


# --------------------------------------------------------------------------- DART and deeper goals
def test_dart_noise_moves_the_camera_off_the_label_and_is_seeded(sim):
    runner = EpisodeRunner(sim, MotionExecutor(sim.kinematics), RunnerConfig(hold_steps=3))
    eps, labels = [], []
    for _ in range(2):
        noisy = NoisyExpert(ScriptedExpert(), scale=2.0, seed=5)
        ep = runner.run(noisy, 7, SceneConfig(crop="pepper"), 0, wrap_viewpoint=True)
        eps.append(ep)
        labels.append(noisy.episode_labels(ep.length))
    assert np.array_equal(eps[0].command, eps[1].command) and np.array_equal(labels[0], labels[1])
    ep, lab = eps[0], labels[0]
    assert ep.success and lab.shape == (ep.length, 6) and not np.any(lab[-1])
    # what was executed (command) is not what is learned (the clean expert command)
    moving = np.linalg.norm(lab[:, :3], axis=1) > 0.02
    assert np.mean(np.linalg.norm(ep.command[moving, :3] - lab[moving, :3], axis=1)) > 0.003
    assert np.all(np.linalg.norm(lab[:, :3], axis=1) <= 0.1 + 1e-9)  # labels obey the speed limit


def test_hvp_collect_noise_records_each_episodes_noise_scale(tmp_path):
    from harvest_view_planning.episodes.dataset import load_dataset
    from harvest_view_planning.experiments.collect import CollectSpec, collect
    collect(CollectSpec(episodes=1, seed=0, crop="pepper", noise=1.5, goal_depth=0.3, out=tmp_path), progress=False)
    (ep,) = load_dataset(tmp_path)
    assert ep.metadata["dart_noise"] == 1.5 and 0 < ep.metadata["dart_episode_scale"] <= 1.5


def test_hvp_collect_records_plants_that_drift_late_and_an_expert_that_follows_them(tmp_path):
    from harvest_view_planning.episodes.dataset import load_dataset
    from harvest_view_planning.experiments.collect import CollectSpec, collect
    spec = dict(episodes=1, seed=0, crop="pepper", disturbance="offset", disturbance_m=0.06, offset_start_s=0.5)
    collect(CollectSpec(**spec, track_target=True, out=tmp_path / "t"), progress=False)
    collect(CollectSpec(**spec, out=tmp_path / "p"), progress=False)
    (tracked,), (plain,) = load_dataset(tmp_path / "t"), load_dataset(tmp_path / "p")
    assert tracked.metadata["track_target"] is True and "track_target" not in plain.metadata
    assert np.array_equal(tracked.delta_pose[:6], plain.delta_pose[:6])  # the camera moves alike until the fruit does
    n = min(len(tracked.action), len(plain.action))
    assert not np.allclose(tracked.action[:n], plain.action[:n])


def test_hvp_collect_expert_feedback_says_so_in_each_episode(tmp_path):
    from harvest_view_planning.episodes.dataset import load_dataset
    from harvest_view_planning.experiments.collect import CollectSpec, collect
    spec = dict(episodes=1, seed=0, crop="pepper", noise=1.5, goal_depth=0.3)
    collect(CollectSpec(**spec, expert="feedback", out=tmp_path / "f"), progress=False)
    collect(CollectSpec(**spec, out=tmp_path / "p"), progress=False)
    (feedback,), (path,) = load_dataset(tmp_path / "f"), load_dataset(tmp_path / "p")
    assert feedback.metadata["expert"] == "feedback" and "expert" not in path.metadata
    assert feedback.metadata["dart_episode_scale"] == path.metadata["dart_episode_scale"]  # the same noise draw
    n = min(len(feedback.action), len(path.action))
    assert not np.allclose(feedback.action[:n], path.action[:n])
    with pytest.raises(SceneError, match="--expert must be one of path, feedback"):
        CollectSpec(**spec, expert="oracle")


def test_deeper_goals_end_further_inside_the_ideal_region(sim):
    seed, cfg = 3, SceneConfig(crop="pepper", occlusion="heavy")
    runner = EpisodeRunner(sim, MotionExecutor(sim.kinematics), RunnerConfig(hold_steps=3))
    plain = runner.run(ScriptedExpert(), seed, cfg, 0)
    deep = runner.run(ScriptedExpert(ExpertConfig(goal_depth=0.5)), seed, cfg, 0)
    assert plain.success and deep.success
    travel = [np.linalg.norm(e.camera_pose[-1, :3, 3] - e.camera_pose[0, :3, 3]) for e in (plain, deep)]
    assert travel[1] > travel[0] + 0.005
    assert deep.visible_fraction[-1] >= plain.visible_fraction[-1]


# --------------------------------------------------------------------------- done head, Δp, augmentation
def _policy(**changes) -> ACTPolicy:
    torch.manual_seed(0)
    return ACTPolicy(ACTConfig(**{**SMALL, **changes})).eval()


def _obs(step=0, ok=True):
    rng = np.random.default_rng(step)
    return Observation(rng.integers(0, 255, (24, 32, 3), dtype=np.uint8), np.full((24, 32), 0.4, np.float32),
                       np.zeros(6), step, 0.1 * step, last_action_ok=ok)


def test_a_new_planner_has_run_the_network_once_and_starts_a_fresh_episode():
    """The warm-up pass (torch's first call costs about 0.1 s of CPU, which the runner would count
    as the first episode's thinking time) leaves nothing behind: the first step is a fresh one's."""
    policy = _policy(temporal_ensemble=True)
    calls = []
    policy.model.image_proj.register_forward_hook(lambda *a: calls.append(1))
    planner = ActPlanner(policy)
    assert len(calls) == 1
    first = planner.act(_obs(0))
    planner.act(_obs(1))
    planner.reset()
    assert np.array_equal(planner.act(_obs(0)), first)


@pytest.mark.parametrize("bias, stops", [(10.0, True), (-10.0, False)])
def test_the_done_head_is_the_stop_rule(bias, stops):
    policy = _policy(done_head=True, done_patience=2)
    torch.nn.init.constant_(policy.model.done_head[-1].bias, bias)
    planner = ActPlanner(policy)
    planner.reset()
    twists = [planner.act(_obs(k)) for k in range(4)]
    assert planner.done() == stops
    if stops:  # P(ideal) > threshold on steps 0 and 1: the second is already the stop
        assert np.any(twists[0]) and not np.any(twists[1]) and not np.any(twists[3])
    assert 0 <= policy.last_done_probability <= 1


@pytest.mark.parametrize("run_on", [1, 3])
def test_after_the_rule_fires_the_policy_drives_on_for_its_run_on_steps(run_on):
    policy = _policy(done_head=True, done_patience=2, done_run_on=run_on)
    torch.nn.init.constant_(policy.model.done_head[-1].bias, 10.0)  # looks ideal from the first step
    planner = ActPlanner(policy)
    planner.reset()
    twists = [planner.act(_obs(k)) for k in range(8)]
    fired = 1  # the second step in a row above the threshold
    assert all(np.any(t) for t in twists[:fired + run_on]) and not np.any(twists[fired + run_on])
    assert all(not np.any(t) for t in twists[fired + run_on:]) and planner.done()
    planner.reset()  # a new episode counts afresh
    assert np.any(planner.act(_obs(0))) and not planner.done()


@pytest.mark.parametrize("floor, done_bias, scaled", [(0.02, -10.0, True), (0.02, 10.0, False), (0.0, -10.0, False)])
def test_a_creep_is_scaled_up_to_the_floor_while_the_view_does_not_look_ideal(floor, done_bias, scaled):
    policy = _policy(done_head=True, done_patience=50, creep_floor_mps=floor)
    creep = torch.tensor([0.003, -0.004, 0.0, 0.01, 0.0, 0.0])  # 5 mm/s, the stats are mean 0, std 1
    torch.nn.init.zeros_(policy.model.head[-1].weight)
    with torch.no_grad():
        policy.model.head[-1].bias.copy_(creep)
    torch.nn.init.constant_(policy.model.done_head[-1].bias, done_bias)
    planner = ActPlanner(policy)
    planner.reset()
    twist = planner.act(_obs(0))
    want = creep.numpy() * (floor / 0.005 if scaled else 1.0)
    np.testing.assert_allclose(twist, want, rtol=1e-5, atol=1e-7)  # direction and rotation kept
    if scaled:
        assert np.linalg.norm(twist[:3]) == pytest.approx(floor)


def test_a_twist_that_holds_still_is_not_taken_for_a_creep():
    policy = _policy(done_head=True, done_patience=50, creep_floor_mps=0.02)
    hold = torch.tensor([5e-5, 0.0, 0.0, 0.0, 0.0, 0.0])  # 0.05 mm/s: noise around zero
    torch.nn.init.zeros_(policy.model.head[-1].weight)
    with torch.no_grad():
        policy.model.head[-1].bias.copy_(hold)
    torch.nn.init.constant_(policy.model.done_head[-1].bias, -10.0)
    planner = ActPlanner(policy)
    planner.reset()
    np.testing.assert_allclose(planner.act(_obs(0)), hold.numpy(), rtol=1e-5, atol=1e-9)


def test_the_done_head_learns_from_the_ideal_view_labels():
    policy = _policy(done_head=True).train()
    b = 4
    batch = {"image": torch.rand(b, 4, 24, 32), "delta_pose": torch.zeros(b, 6), "action": torch.zeros(b, 5, 6),
             "action_is_pad": torch.zeros(b, 5, dtype=torch.bool), "done": torch.tensor([1.0, 0.0, 1.0, 0.0])}
    loss, parts = policy(batch)
    assert "done" in parts and parts["done"] > 0
    without = dict(batch)
    without["done"] = 1 - batch["done"]
    assert policy(without)[1]["done"] != pytest.approx(parts["done"])  # the labels matter


@pytest.mark.parametrize("source", ["pool", "grid"])
def test_a_grid_done_head_sees_where_features_are_and_a_pooled_one_does_not(source):
    """Moving the backbone's features between cells (a forward hook rolls its map) leaves a pooled
    done head unchanged; the grid head, which reads the map cell by cell, sees the move."""
    policy = _policy(done_head=True, done_head_input=source, image_width=96, image_height=64)  # a 2 x 3 map
    image, dp, z = torch.rand(1, 4, 64, 96), torch.zeros(1, 6), torch.zeros(1, SMALL["latent_dim"])
    with torch.no_grad():
        plain = policy.model.decode_with_done(image, dp, z)[1]
        hook = policy.model.backbone.layer4.register_forward_hook(lambda m, i, out: torch.roll(out, 1, dims=3))
        moved = policy.model.decode_with_done(image, dp, z)[1]
        hook.remove()
    assert torch.allclose(plain, moved, atol=1e-6) == (source == "pool")


def test_the_done_head_input_is_checked():
    with pytest.raises(Exception, match="done_head_input"):
        ACTConfig(done_head_input="tokens")


def test_without_delta_pose_the_network_never_sees_it():
    policy = _policy(use_delta_pose=False)
    image = torch.rand(1, 4, 24, 32)
    a = policy.predict_action_chunk(image, torch.zeros(1, 6))
    b = policy.predict_action_chunk(image, torch.full((1, 6), 0.05))
    assert torch.equal(a, b)
    with_dp = _policy()
    assert not torch.equal(with_dp.predict_action_chunk(image, torch.zeros(1, 6)),
                           with_dp.predict_action_chunk(image, torch.full((1, 6), 0.05)))


def test_a_refused_twist_is_not_re_sent_unchanged():
    planner = ActPlanner(_policy(refusal_backoff=0.5))
    planner.reset()
    first = planner.act(_obs(1, ok=True))
    planner.reset()
    refused_once = planner.act(_obs(1, ok=False))
    refused_twice = planner.act(_obs(1, ok=False))
    np.testing.assert_allclose(refused_once, 0.5 * first, rtol=1e-5, atol=1e-9)
    np.testing.assert_allclose(refused_twice, 0.25 * first, rtol=1e-5, atol=1e-9)
    old = ActPlanner(_policy())  # older checkpoints: refusal_backoff 1, re-sent as before
    old.reset()
    np.testing.assert_allclose(old.act(_obs(1, ok=False)), first, rtol=1e-5, atol=1e-9)


@pytest.mark.parametrize("hold, scales", [(0, [0.5, 0.25, 1, 1, 1, 1, 1]),
                                          (2, [0.5, 0.25, 0.25, 0.5, 0.5, 1, 1])])
def test_after_refusals_the_backed_off_scale_is_held_for_its_steps_then_raised(hold, scales):
    """Two refusals, then executed actions: with refusal_hold_steps the halved twist that got
    through is kept for that many actions before each doubling, instead of the full twist the
    arm just refused."""
    planner = ActPlanner(_policy(refusal_backoff=0.5, refusal_hold_steps=hold))
    planner.reset()
    full = planner.act(_obs(1, ok=True))
    planner.reset()
    sent = [planner.act(_obs(1, ok=ok)) for ok in (False, False, True, True, True, True, True)]
    for twist, scale in zip(sent, scales):
        np.testing.assert_allclose(twist, scale * full, rtol=1e-5, atol=1e-9)


def test_image_augmentation_is_seeded_bounded_and_changes_the_image():
    cfg = ACTConfig(**SMALL, augment_shift_px=3, augment_colour=0.2, augment_depth_noise_m=0.01)
    x = np.random.default_rng(0).random((6, 4, 24, 32), dtype=np.float32)
    x[:, 3, :5] = 0.0  # no return stays no return
    a = augment_images(x, cfg, np.random.default_rng(1))
    b = augment_images(x, cfg, np.random.default_rng(1))
    assert np.array_equal(a, b) and a.shape == x.shape and not np.allclose(a, x)
    assert a.min() >= 0 and a.max() <= 1
    plain = augment_images(x, ACTConfig(**SMALL), np.random.default_rng(1))
    assert np.array_equal(plain, x)


def test_delta_pose_dropout_zeroes_about_its_share_of_samples():
    cfg = ACTConfig(**SMALL, delta_pose_dropout=0.5)
    dp = np.ones((2000, 6), np.float32)
    out = augment_delta_pose(dp, cfg, np.random.default_rng(0), None)
    zeroed = np.mean(~out.any(axis=1))
    assert 0.45 < zeroed < 0.55 and np.all((out == 0) | (out == 1))


# --------------------------------------------------------------------------- plants that move
def _visibility_trace(sim, disturbance, seed=TEST_SEED_OFFSET, steps=20, **sizes):
    sim.reset(seed, SceneConfig(crop="pepper", disturbance=disturbance, **sizes), 0, 72)
    out = []
    for _ in range(steps):
        for _ in range(10):
            sim.step()
        out.append((sim.visibility().visible_fraction, sim.world.scene.target_position.copy()))
    return out


def test_without_disturbance_the_world_stands_still(sim):
    trace = _visibility_trace(sim, "none")
    assert len({round(v, 6) for v, _ in trace}) == 1


def test_swaying_leaves_change_the_view_deterministically_and_leave_the_target(sim):
    a, b = _visibility_trace(sim, "sway"), _visibility_trace(sim, "sway")
    assert [v for v, _ in a] == [v for v, _ in b]  # seeded: the same motion every time
    assert max(v for v, _ in a) - min(v for v, _ in a) > 0.05  # leaves move across the fruit
    assert np.allclose(a[0][1], a[-1][1])  # the target itself stays
    rest = _visibility_trace(sim, "none", steps=1)[0][1]
    assert np.allclose(a[0][1], rest)


def test_a_target_offset_moves_the_fruit_and_the_ground_truth_with_it(sim):
    trace = _visibility_trace(sim, "offset", steps=10)
    rest = _visibility_trace(sim, "none", steps=1)[0][1]
    shift = np.linalg.norm(trace[-1][1] - rest)
    assert shift == pytest.approx(0.03, abs=1e-6)  # 3 cm, reached after the 0.5 s ramp
    assert trace[-1][0] != trace[0][0]
    # the next reset starts from the undisturbed scene again
    sim.reset(TEST_SEED_OFFSET, SceneConfig(crop="pepper"), 0, 72)
    assert np.allclose(sim.world.scene.target_position, rest)


def test_a_later_larger_drift_starts_when_asked_and_goes_as_far(sim):
    rest = _visibility_trace(sim, "none", steps=1)[0][1]
    trace = _visibility_trace(sim, "offset", steps=16, target_offset_m=0.06, offset_start_s=1.0)
    shifts = [np.linalg.norm(p - rest) for _, p in trace]  # after 0.1 s, 0.2 s, ... 1.6 s
    assert max(shifts[:10]) == 0.0  # still where the first frame showed it at 1.0 s
    assert shifts[10] > 0 and shifts[-1] == pytest.approx(0.06, abs=1e-6)  # 6 cm once the 0.5 s ramp is over
    default = _visibility_trace(sim, "offset", steps=10)
    direction = (trace[-1][1] - rest) / 0.06
    assert np.allclose(default[-1][1] - rest, 0.03 * direction, atol=1e-6)  # the seed's direction, either size


def test_a_scene_plan_gives_every_episode_its_disturbance_size_and_refuses_one_out_of_range():
    from harvest_view_planning.errors import HvpError
    from harvest_view_planning.world.sceneplan import ScenePlan
    plan = ScenePlan(3, 0, "pepper", "mixed", "val", "sway+offset", 0.05, 0.8)
    _, cfg, _ = plan.episode(2)
    assert (cfg.disturbance, cfg.sway_amplitude_m, cfg.target_offset_m, cfg.offset_start_s) == ("sway+offset", 0.05, 0.05, 0.8)
    default = ScenePlan(3, 0, "pepper", "mixed", "val", "offset").episode(2)[1]
    assert (default.target_offset_m, default.offset_start_s) == (0.03, 0.1)
    for bad in (dict(disturbance_m=0.5), dict(offset_start_s=-1.0)):
        with pytest.raises(HvpError, match=next(iter(bad))):
            ScenePlan(3, 0, "pepper", "mixed", "val", "offset", **bad)


def test_a_range_of_drift_starts_gives_each_scene_its_own_from_its_seed():
    from harvest_view_planning.errors import HvpError
    from harvest_view_planning.world.sceneplan import ScenePlan
    plan = ScenePlan(40, 0, "pepper", "mixed", "val", "offset", 0.06, (0.1, 1.5))
    starts = [plan.episode(i)[1].offset_start_s for i in range(40)]
    assert all(0.1 <= t <= 1.5 for t in starts) and len(set(starts)) > 20  # drawn per scene, spread over the range
    assert min(starts) < 0.5 and max(starts) > 1.1
    again = ScenePlan(40, 0, "pepper", "mixed", "val", "offset", 0.06, [0.1, 1.5])  # a list (JSON) reads alike
    assert [again.episode(i)[1].offset_start_s for i in range(40)] == starts and again.offset_start_s == (0.1, 1.5)
    # a scene's start depends on its seed alone, not on where it sits in the plan
    later = ScenePlan(10, 30, "pepper", "mixed", "val", "offset", 0.06, (0.1, 1.5))
    assert [later.episode(i)[1].offset_start_s for i in range(10)] == starts[30:]
    assert ScenePlan(3, 0, "pepper", "mixed", "val", "offset", 0.06, (0.7, 0.7)).episode(1)[1].offset_start_s == 0.7
    for bad in ((1.5, 0.1), (0.1, 11.0), (0.1,), (0.1, 0.5, 0.9)):
        with pytest.raises(HvpError, match="lo <= hi"):
            ScenePlan(3, 0, "pepper", "mixed", "val", "offset", offset_start_s=bad)


def test_an_episode_on_moving_plants_records_how_they_moved(sim):
    from harvest_view_planning.world.sceneplan import ScenePlan
    runner = EpisodeRunner(sim, MotionExecutor(sim.kinematics), RunnerConfig(max_steps=2))
    seed, cfg, vp = ScenePlan(1, 0, "pepper", "light", "val", "sway+offset", 0.05, (0.2, 1.2)).episode(0)
    meta = runner.run(ScriptedExpert(), seed, cfg, vp).metadata
    assert (meta["disturbance"], meta["sway_amplitude_m"], meta["target_offset_m"]) == ("sway+offset", 0.05, 0.05)
    assert meta["offset_start_s"] == cfg.offset_start_s and 0.2 <= meta["offset_start_s"] <= 1.2
    sway = runner.run(ScriptedExpert(), seed, SceneConfig.moving("pepper", "light", "sway"), vp).metadata
    assert sway["disturbance"] == "sway" and "offset_start_s" not in sway and "target_offset_m" not in sway
    still = runner.run(ScriptedExpert(), seed, SceneConfig(crop="pepper", occlusion="light"), vp).metadata
    assert still["disturbance"] == "none" and not {"sway_amplitude_m", "target_offset_m", "offset_start_s"} & set(still)


def test_an_unknown_disturbance_is_refused():
    from harvest_view_planning.errors import ConfigError
    with pytest.raises(ConfigError, match="disturbance"):
        SceneConfig(disturbance="earthquake")


# --------------------------------------------------------------------------- DAgger fine-tuning, stop-rule tuning
def test_fine_tuning_from_a_checkpoint_keeps_its_statistics_and_seen_scenes(tmp_path):
    from harvest_view_planning.act.policy import load_checkpoint
    from harvest_view_planning.act.train import train
    from harvest_view_planning.experiments.collect import CollectSpec, collect
    collect(CollectSpec(episodes=2, seed=40, out=tmp_path / "a"), progress=False)
    collect(CollectSpec(episodes=2, seed=50, out=tmp_path / "b"), progress=False)
    cfg = ACTConfig(**{**SMALL, "image_width": 128, "image_height": 96}, done_head=True, val_fraction=0.0, batch_size=4)
    train(tmp_path / "a", tmp_path / "first", cfg, steps=2, progress=False)
    first = load_checkpoint(tmp_path / "first" / "policy.pt")
    m = train(tmp_path / "b", tmp_path / "second", cfg, steps=2, progress=False, init=tmp_path / "first" / "policy.pt")
    second = load_checkpoint(tmp_path / "second" / "policy.pt")
    for k, v in first.get_stats().items():
        np.testing.assert_array_equal(second.get_stats()[k], v)  # the weights were fitted to these
    assert set(m["train_seeds"]) == {40, 41, 50, 51}  # evaluation still refuses the first run's scenes
    assert m["init"]["checkpoint"].endswith("policy.pt")
    from harvest_view_planning.errors import ConfigError
    with pytest.raises(ConfigError, match="does not fit"):
        train(tmp_path / "b", tmp_path / "third", cfg.replace(hidden_dim=32), steps=1, progress=False,
              init=tmp_path / "first" / "policy.pt")


def test_training_the_done_head_alone_leaves_the_motion_bit_for_bit(tmp_path):
    """trained_parts: done_head changes the done head and nothing else: no other weight, no
    batch-norm statistic (the backbone stays in eval mode), so the initial policy's motion is kept."""
    from harvest_view_planning.act.policy import load_checkpoint
    from harvest_view_planning.act.train import train
    from harvest_view_planning.errors import ConfigError
    from harvest_view_planning.experiments.collect import CollectSpec, collect
    collect(CollectSpec(episodes=2, seed=60, out=tmp_path / "a"), progress=False)
    cfg = ACTConfig(**{**SMALL, "image_width": 128, "image_height": 96}, done_head=True, val_fraction=0.0,
                    batch_size=4, augment_shift_px=2, delta_pose_dropout=0.5)
    train(tmp_path / "a", tmp_path / "first", cfg, steps=2, progress=False)
    head_only = cfg.replace(trained_parts="done_head", lr=1e-2)
    with pytest.raises(ConfigError, match="--init"):
        train(tmp_path / "a", tmp_path / "x", head_only, steps=1, progress=False)
    train(tmp_path / "a", tmp_path / "second", head_only, steps=3, progress=False,
          init=tmp_path / "first" / "policy.pt")
    first = load_checkpoint(tmp_path / "first" / "policy.pt").state_dict()
    second = load_checkpoint(tmp_path / "second" / "policy.pt").state_dict()
    assert first.keys() == second.keys()
    head = [k for k in first if ".done_head." in k]
    assert head and any(not torch.equal(first[k], second[k]) for k in head)  # the stop rule learnt
    changed = [k for k in first if k not in head and not torch.equal(first[k], second[k])]
    assert not changed, changed  # running_mean, running_var, num_batches_tracked included
    # With a moving average of the weights (act.ema_decay) the frozen rest is copied, not averaged.
    train(tmp_path / "a", tmp_path / "ema", head_only.replace(ema_decay=0.9), steps=3, progress=False,
          init=tmp_path / "first" / "policy.pt")
    ema = load_checkpoint(tmp_path / "ema" / "policy.pt").state_dict()
    assert any(not torch.equal(second[k], ema[k]) for k in head)  # the head is the average
    changed = [k for k in first if k not in head and not torch.equal(first[k], ema[k])]
    assert not changed, changed
    with pytest.raises(HvpError, match="trained_parts"):
        ACTConfig(trained_parts="done_head")  # a done head to train is needed
    # A done head that reads more (layer3's map too) starts afresh, every layer of it (a learning
    # rate of 1e-12 leaves it at its seeded initialisation), on the same frozen rest.
    layer3 = head_only.replace(done_head_input="grid+layer3", lr=1e-12)
    train(tmp_path / "a", tmp_path / "third", layer3, steps=2, progress=False, init=tmp_path / "first" / "policy.pt")
    third = load_checkpoint(tmp_path / "third" / "policy.pt")
    w = SMALL["backbone_width"]
    assert third.model.done_head[0].in_features == 8 * w * 3 * 4 + 4 * w * 6 * 8  # 128 x 96: 3 x 4 and 6 x 8 maps
    torch.manual_seed(layer3.seed)
    fresh = ACTPolicy(layer3).state_dict()
    third = third.state_dict()
    for k in ("model.done_head.2.weight", "model.done_head.2.bias"):  # the same shape as the init's last layer
        assert torch.allclose(third[k], fresh[k], atol=1e-6) and not torch.equal(third[k], first[k])
    assert not [k for k in first if k not in head and not torch.equal(first[k], third[k])]
    with pytest.raises(HvpError, match="done_weight"):
        head_only.replace(done_weight=0.0)  # nothing would train


def test_a_done_head_with_its_own_backbone_trains_alone_and_its_batch_norm_learns(tmp_path):
    """done_head_input: own: the stop rule reads a backbone of its own, trained with it
    (batch-norm statistics too), while the motion's backbone and everything else stay bit for
    bit the init's; the P(ideal) it gives depends on the image."""
    from harvest_view_planning.act.policy import load_checkpoint
    from harvest_view_planning.act.train import train
    from harvest_view_planning.experiments.collect import CollectSpec, collect
    collect(CollectSpec(episodes=2, seed=62, out=tmp_path / "a"), progress=False)
    cfg = ACTConfig(**{**SMALL, "image_width": 128, "image_height": 96}, done_head=True, val_fraction=0.0,
                    batch_size=4)
    train(tmp_path / "a", tmp_path / "first", cfg, steps=2, progress=False)
    own = cfg.replace(trained_parts="done_head", done_head_input="own", lr=1e-2)
    train(tmp_path / "a", tmp_path / "second", own, steps=3, progress=False, init=tmp_path / "first" / "policy.pt")
    first = load_checkpoint(tmp_path / "first" / "policy.pt").state_dict()
    second_policy = load_checkpoint(tmp_path / "second" / "policy.pt")
    second = second_policy.state_dict()
    assert not [k for k in first if ".done_head." not in k and not torch.equal(first[k], second[k])]
    stats = [k for k in second if k.startswith("model.done_head.backbone.") and k.endswith("running_mean")]
    assert stats and all(second[k].abs().sum() > 0 for k in stats)  # its batch norm saw the data
    assert any(k.startswith("model.done_head.mlp.") for k in second)
    with pytest.raises(HvpError, match="visible_weight"):
        own.replace(visible_weight=0.5)
    model = second_policy.model.eval()
    images = torch.rand(2, 4, 96, 128)
    with torch.no_grad():
        _, done = model.decode_with_done(images, torch.zeros(2, 6), torch.zeros(2, SMALL.get("latent_dim", 32)))
    assert done.shape == (2,) and not torch.equal(done[0], done[1])


def test_the_stop_rule_can_be_overridden_for_tuning_and_is_recorded(tmp_path):
    from harvest_view_planning.act.policy import save_checkpoint
    policy = _policy(done_head=True, **{"image_width": 128, "image_height": 96})
    torch.nn.init.constant_(policy.model.done_head[-1].bias, 10.0)  # P(ideal) ~ 1 everywhere
    ckpt = save_checkpoint(tmp_path / "p.pt", policy)
    stops = evaluate(EvalSpec(checkpoint=str(ckpt), scenes=1, split="val", max_steps=6), progress=False)
    never = evaluate(EvalSpec(checkpoint=str(ckpt), scenes=1, split="val", max_steps=6,
                              stop_overrides={"done_threshold": 0.99999999}), progress=False)
    assert stops["stopped"] == 1 and stops["mean_steps"] == 2  # stopped on its second step
    assert never["stopped"] == 0 and never["mean_steps"] == 6
    assert never["stop_rule"]["done_threshold"] == 0.99999999 and never["stop_overrides"]


def test_the_ablation_table_gives_the_closed_loop_gain_on_shared_scenes(tmp_path):
    from harvest_view_planning.experiments.evaluate import summarise, write_results
    from harvest_view_planning.experiments.report import ablation_table, load_run

    def run(name, ablation, outcomes, stops):
        rows = [dict(seed=900000 + i, crop="pepper", success=ok, time_s=1.0 if ok else float("nan"), steps=10,
                     path_length_m=0.1, joint_travel_rad=1.0, ik_failures=0, wall_time_per_step_s=0.004,
                     stopped=stop, stopped_at_ideal=stop, time_to_stop_s=1.0 if stop else float("nan"))
                for i, (ok, stop) in enumerate(zip(outcomes, stops))]
        write_results(tmp_path / name, rows, {"planner": "act", "checkpoint": "models/x.pt", "split": "val",
                                              "ablation": ablation, "temporal_ensemble": False, **summarise(rows)})
        return load_run(tmp_path / name)
    table = ablation_table([run("live", None, [True] * 8 + [False] * 2, [True] * 7 + [False] * 3),
                            run("frozen", "frozen-image", [True] * 5 + [False] * 5, [True] + [False] * 9)])
    assert "+30 points (10 scenes)" in table and "8/10 = 80%" in table and "5/10 = 50%" in table
    row = table.splitlines()[-1].split("|")
    assert row[-2].strip() == "+60 points (10 scenes)"  # stopped at ideal: 7 live, 1 frozen


def test_with_a_twist_bound_the_done_head_stops_only_a_policy_that_wants_to_hold():
    policy = _policy(done_head=True, done_patience=2, done_max_twist=1e-9)  # no twist is ever that small
    torch.nn.init.constant_(policy.model.done_head[-1].bias, 10.0)  # the image "looks ideal" throughout
    planner = ActPlanner(policy)
    planner.reset()
    twists = [planner.act(_obs(k)) for k in range(4)]
    assert not planner.done() and all(np.any(t) for t in twists)
    policy.config.done_max_twist = 1e9  # any twist is small enough: the head alone decides again
    planner.reset()
    [planner.act(_obs(k)) for k in range(2)]
    assert planner.done()


def test_the_episode_rules_every_path_applies():
    """EpisodeRules is what the runner, planner_node and demo_node ask: a planner that says done
    while it still moves is moving; without run_on the rows after the first ideal view go."""
    from harvest_view_planning.episodes.episode import EpisodeRules
    rules = EpisodeRules(max_steps=5, run_on=False, hold_steps=2)
    assert not EpisodeRules.planner_stops(True, [0.01, 0, 0, 0, 0, 0]) and EpisodeRules.planner_stops(True, np.zeros(6))
    assert not EpisodeRules.planner_stops(False, np.zeros(6))
    assert rules.budget_used(5) and not rules.budget_used(4)
    assert rules.ends_at_ideal(True, held=2) and not rules.ends_at_ideal(True, held=1) and not rules.ends_at_ideal(False, 9)
    assert rules.kept_rows(12, 7) == 7 and rules.kept_rows(12, -1) == 12
    on = EpisodeRules(run_on=True)
    assert not on.ends_at_ideal(True, 99) and on.kept_rows(12, 7) == 12
    assert EpisodeRules.stopped_at_ideal(True, True) and not EpisodeRules.stopped_at_ideal(True, False)
