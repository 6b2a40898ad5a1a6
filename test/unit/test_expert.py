"""The scripted expert through the episode runner (the same runner every planner uses)."""
import numpy as np
import pytest

from harvest_view_planning.world.config import OCCLUSION_LEVELS, SceneConfig
from harvest_view_planning.world.crops import CROP_NAMES
from harvest_view_planning.episodes.episode import EpisodeRunner, RunnerConfig
from harvest_view_planning.planners.expert import ScriptedExpert, smooth_trapezoid
from harvest_view_planning.arm.motion import MotionExecutor, MotionLimits


@pytest.fixture(scope="module")
def episodes(sim):
    runner = EpisodeRunner(sim, MotionExecutor(sim.kinematics), RunnerConfig(hold_steps=3))
    expert = ScriptedExpert()
    out = []
    for i in range(20):  # 20 seeded viewpoints over every crop and occlusion level
        cfg = SceneConfig(crop=CROP_NAMES[i % 9], occlusion=OCCLUSION_LEVELS[i % 3])
        out.append(runner.run(expert, 500 + i, cfg, viewpoint=i, wrap_viewpoint=True))
    return out


def test_expert_reaches_an_ideal_view_from_at_least_95_percent(episodes):
    ok = sum(e.success for e in episodes)
    assert ok / len(episodes) >= 0.95, [e.metadata for e in episodes if not e.success]
    for e in episodes:
        assert e.metadata["initial_visible_fraction"] < 0.6  # every start was occluded


def test_expert_moves_smoothly_within_the_limits_and_holds_at_the_end(episodes):
    lim = MotionLimits()
    for e in (e for e in episodes if e.success):
        v = np.linalg.norm(e.command[:, :3], axis=1)
        w = np.linalg.norm(e.command[:, 3:], axis=1)
        assert v.max() <= lim.max_linear_speed_mps + 1e-9 and w.max() <= lim.max_angular_speed_rad_s + 1e-9
        assert e.metadata["ik_failures"] == 0
        assert not np.any(e.command[-4:])  # the last steps hold still
        assert e.ideal_view[-1]


def test_smooth_trapezoid_starts_and_ends_at_rest():
    t = np.linspace(0, 2.0, 201)
    s = smooth_trapezoid(2.0, 0.3, t)
    assert s[0] == 0 and s[-1] == pytest.approx(1.0)
    assert np.all(np.diff(s) >= -1e-12)
    v = np.gradient(s, t)
    assert v[0] < 0.05 and v[-1] < 0.05 and v.max() == pytest.approx(1 / 1.7, rel=0.02)


def test_a_tracking_expert_under_dart_noise_searches_again_when_the_moved_goal_is_no_ideal_view(sim):
    """Noisy commands never bring the camera within a millimetre of the moved goal: the gap is
    closed only while it is wider than track_tolerance_m, then the path's end is judged as the
    plain expert's is. (With a millimetre, this episode of hvp collect --track-target --noise 1.5
    chased its goal for all 50 steps and never found the ideal view; so did 5 of 6 such failures.)"""
    from harvest_view_planning.experiments.collect import CollectSpec, NoisyExpert
    from harvest_view_planning.planners.expert import ExpertConfig
    spec = CollectSpec(episodes=100, seed=200, crop="pepper", noise=1.5, goal_depth=0.3, disturbance="sway+offset",
                       track_target=True, out="unused")
    runner = EpisodeRunner(sim, MotionExecutor(sim.kinematics), RunnerConfig(hold_steps=spec.hold_steps,
                                                                             max_steps=spec.max_steps))
    seed, cfg, vp = spec.episode_plan(42)
    expert = ScriptedExpert(ExpertConfig(goal_depth=0.3, track_target=True))
    ep = runner.run(NoisyExpert(expert, 1.5, 200), seed, cfg, vp, spec.density, wrap_viewpoint=True)
    assert ep.metadata["success"] and expert.replans >= 1, (ep.metadata["steps"], expert.replans)


def test_a_tracking_expert_declares_itself_done_as_near_the_moved_goal_as_it_closes_the_gap(sim):
    """It closes the gap to a moved goal to track_tolerance_m, so that is as good as its path's end:
    with done() still asking for a millimetre, this late-drift scene ran its 50 steps in an ideal
    view without the expert ever stopping (as 17 of 92 such scenes did)."""
    from harvest_view_planning.planners.expert import ExpertConfig
    from harvest_view_planning.world.sceneplan import ScenePlan
    runner = EpisodeRunner(sim, MotionExecutor(sim.kinematics), RunnerConfig(stop_on_success=False))
    seed, cfg, vp = ScenePlan(13, 0, "pepper", "mixed", "val", "offset", 0.06, 1.0).episode(12)
    ep = runner.run(ScriptedExpert(ExpertConfig(track_target=True)), seed, cfg, vp, 72, wrap_viewpoint=True)
    assert ep.metadata["success"] and ep.metadata["stopped_at_ideal"], ep.metadata["steps"]


def test_an_expert_that_tracks_the_target_keeps_the_view_it_chose_when_the_fruit_drifts(sim):
    from harvest_view_planning.planners.expert import ExpertConfig
    runner = EpisodeRunner(sim, MotionExecutor(sim.kinematics), RunnerConfig(hold_steps=40))  # to the path's end
    cfg = SceneConfig(crop="pepper", occlusion="medium", disturbance="offset", target_offset_m=0.06,
                      offset_start_s=0.3)
    ends = {}
    for track in (False, True):
        expert = ScriptedExpert(ExpertConfig(track_target=track))
        runner.run(expert, 513, cfg, viewpoint=0, wrap_viewpoint=True)  # one plan, no replan, either way
        plan, target = expert.plan, sim.world.scene.target_position
        ends[track] = (sim.camera_pose_world()[:3, 3] - target, plan.goal[:3, 3] - plan.target, target - plan.target)
    seen_from, chosen, moved = ends[True]
    assert np.linalg.norm(moved) == pytest.approx(0.06, abs=1e-6)  # the whole drift came after its plan
    tracked = np.linalg.norm(seen_from - chosen)
    seen_from, chosen, moved = ends[False]
    untracked = np.linalg.norm(seen_from - chosen)
    # Round the moved fruit, where it meant to look from (the drift on top of the path's own speed
    # meets the speed limit, and the gap is closed at the path's end); without tracking the path
    # stays where the fruit was.
    assert tracked < 0.002 and untracked > 0.05, (tracked, untracked)
    # On a fruit that stays put the two experts are one.
    still = [runner.run(ScriptedExpert(ExpertConfig(track_target=t)), 513, SceneConfig(crop="pepper"), viewpoint=0,
                        wrap_viewpoint=True).command for t in (False, True)]
    assert np.array_equal(*still)


# --------------------------------------------------------------------------- the feedback expert
def _feedback(goal_depth=0.3):
    from harvest_view_planning.planners.expert import ExpertConfig, FeedbackExpert
    return FeedbackExpert(ScriptedExpert(ExpertConfig(goal_depth=goal_depth)))


def _labels_at(sim, expert, scene_seed, joints_before, joints_now, steps):
    """``expert``'s commands (clamped as NoisyExpert records them) in a fresh episode of the scene
    with the arm put where ``joints_now`` has it, having just come from ``joints_before``, asked at
    each of ``steps``: the state alone, without the way there."""
    from harvest_view_planning.arm.motion import clamp_twist
    from harvest_view_planning.episodes.episode import Observation
    reset = sim.reset(scene_seed, SceneConfig(crop="pepper"), 0, wrap_viewpoint=True)
    expert.reset(sim, reset)
    sim.world.set_joints(joints_before)
    before = sim.camera_pose_world()
    sim.world.set_joints(joints_now)
    frame = np.zeros((1, 1, 3), np.uint8)
    out = []
    for step in steps:
        if hasattr(expert, "last_pose"):
            expert.last_pose = before
        obs = Observation(frame, np.zeros((1, 1), np.float32), np.zeros(6), step, step * 0.1)
        out.append(clamp_twist(expert.act(obs), expert.limits))
    return out


def test_a_feedback_experts_label_is_a_function_of_the_state_not_of_the_clock_or_the_way_there(sim):
    """Under DART noise the path expert's label pulls the camera back to where its path is at
    that step, which no frame shows; the feedback expert's label at a state (pose, last motion,
    goal) is the same whatever step it is and however the camera got there."""
    from harvest_view_planning.experiments.collect import NoisyExpert
    runner = EpisodeRunner(sim, MotionExecutor(sim.kinematics), RunnerConfig(hold_steps=3))
    noisy = NoisyExpert(_feedback(), scale=2.0, seed=5)
    ep = runner.run(noisy, 7, SceneConfig(crop="pepper"), 0, wrap_viewpoint=True)
    labels = noisy.episode_labels(ep.length)
    assert ep.success
    for k in (3, 12):
        assert np.linalg.norm(labels[k, :3]) > 0.02  # moving, off its clean course
        for again in _labels_at(sim, _feedback(), 7, ep.joints[k - 1], ep.joints[k], (0, k, 40)):
            np.testing.assert_allclose(again, labels[k], atol=1e-9)
    # The path expert at the same state answers by the clock: its label there is not one function of it.
    early, late = _labels_at(sim, ScriptedExpert(), 7, ep.joints[7], ep.joints[8], (2, 8))
    assert np.linalg.norm(early[:3] - late[:3]) > 0.01


def test_a_feedback_expert_under_dart_noise_ramps_up_brakes_and_holds_in_an_ideal_view(sim):
    from harvest_view_planning.experiments.collect import NoisyExpert
    runner = EpisodeRunner(sim, MotionExecutor(sim.kinematics), RunnerConfig(hold_steps=3))
    lim = MotionLimits()
    ok = 0
    for i in range(6):
        noisy = NoisyExpert(_feedback(), scale=1.5, seed=i)
        ep = runner.run(noisy, 600 + i, SceneConfig(crop="pepper", occlusion=OCCLUSION_LEVELS[i % 3]), i,
                        wrap_viewpoint=True)
        labels = noisy.episode_labels(ep.length)
        ok += ep.success
        v = np.linalg.norm(labels[:, :3], axis=1)
        assert v.max() <= lim.max_linear_speed_mps + 1e-9
        assert np.linalg.norm(labels[:, 3:], axis=1).max() <= lim.max_angular_speed_rad_s + 1e-9
        # from rest a third of the plateau speed at most (ramp_s 0.3 s at 10 Hz), never a jump to full speed
        assert v[0] <= 0.34 * 0.095 + 1e-9
        if ep.success:
            assert not np.any(labels[-3:]) and ep.ideal_view[-1]  # it holds still, in an ideal view
            moving = np.flatnonzero(v > 0)
            assert v[moving[-1]] < 0.8 * 0.095  # it brakes onto its goal
    assert ok >= 5


def test_a_feedback_expert_heads_for_its_goal_where_the_drifting_fruit_has_taken_it(sim):
    runner = EpisodeRunner(sim, MotionExecutor(sim.kinematics), RunnerConfig(hold_steps=40))  # to its hold
    cfg = SceneConfig(crop="pepper", occlusion="medium", disturbance="offset", target_offset_m=0.06,
                      offset_start_s=0.3)
    expert = _feedback(goal_depth=0.0)
    ep = runner.run(expert, 513, cfg, viewpoint=0, wrap_viewpoint=True)
    plan, target = expert.expert.plan, sim.world.scene.target_position
    assert np.linalg.norm(target - plan.target) == pytest.approx(0.06, abs=1e-6)  # it drifted after the plan
    seen_from, chosen = sim.camera_pose_world()[:3, 3] - target, plan.goal[:3, 3] - plan.target
    assert np.linalg.norm(seen_from - chosen) < 0.0095 and ep.ideal_view[-1] and expert.done()
