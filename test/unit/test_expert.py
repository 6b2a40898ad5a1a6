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
