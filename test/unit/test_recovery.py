"""Recovery demonstrations: the expert takes over from where another planner left the camera."""
import numpy as np

from harvest_view_planning.planners.baselines import RandomPlanner
from harvest_view_planning.world.config import SceneConfig
from harvest_view_planning.episodes.episode import EpisodeRunner, RunnerConfig
from harvest_view_planning.planners.expert import ScriptedExpert
from harvest_view_planning.arm.motion import MotionExecutor
from harvest_view_planning.experiments.recovery import TakeoverPlanner, slice_episode


def test_expert_takes_over_at_the_seeded_step_and_the_slice_is_its_part(sim):
    runner = EpisodeRunner(sim, MotionExecutor(sim.kinematics), RunnerConfig(hold_steps=3, max_steps=75))
    planner = TakeoverPlanner(RandomPlanner(seed=1), ScriptedExpert(), min_step=6, max_step=6)
    ep = runner.run(planner, 7, SceneConfig(crop="pepper", occlusion="medium"), 0)
    assert planner.switch_step == 6 and ep.success
    part = slice_episode(ep, planner.switch_step)
    assert part.length == ep.length - 6 and part.time_s[0] == 0.0
    np.testing.assert_array_equal(part.camera_pose[0], ep.camera_pose[6])
    assert part.metadata["takeover_step"] == 6
    assert part.metadata["success_step"] == ep.metadata["success_step"] - 6
    # Its times count from the takeover, in steps: the stop's too (here one the expert would have
    # declared two steps before the end, after 0.7 s of thinking time), and none of the thinking.
    stopped = slice_episode(ep.rows(slice(None), stop_step=ep.length - 2, time_to_stop_s=9.9, stopped=True,
                                    compute_overflow_s=0.7), 6).metadata
    assert stopped["stop_step"] == ep.length - 8 and stopped["time_to_stop_s"] == (ep.length - 8) / 10.0
    assert stopped["time_to_ideal_s"] == stopped["success_step"] / 10.0 and stopped["compute_overflow_s"] == 0.0
    early = slice_episode(ep.rows(slice(None), stop_step=3, time_to_stop_s=0.3, stopped=True), 6).metadata
    assert early["stop_step"] == -1 and not early["stopped"]  # a stop before the takeover is not the segment's
    # The random walk moved the camera away from the start before the expert took over.
    assert np.linalg.norm(ep.camera_pose[6][:3, 3] - ep.camera_pose[0][:3, 3]) > 0.005


class _StopsAt:
    """Drives forward, then declares itself done at step ``n`` (as a policy stopping short)."""

    name = "stopper"

    def __init__(self, n):
        self.n = n

    def reset(self, sim, reset):
        self.k = 0

    def act(self, obs):
        self.k = obs.step
        return np.zeros(6) if self.done() else np.array([0.03, 0.0, 0.0, 0.0, 0.0, 0.0])

    def done(self):
        return self.k >= self.n


def test_a_policy_stop_hands_over_to_the_expert_at_its_speed_and_labels_its_commands(sim):
    from harvest_view_planning.planners.expert import ExpertConfig
    runner = EpisodeRunner(sim, MotionExecutor(sim.kinematics), RunnerConfig(hold_steps=3, max_steps=75))
    expert = ScriptedExpert(ExpertConfig(ramp_up=False))
    planner = TakeoverPlanner(_StopsAt(4), expert, min_step=30, max_step=30)
    ep = runner.run(planner, 7, SceneConfig(crop="pepper", occlusion="medium"), 0)
    assert planner.switch_step == 4 and ep.success  # the stop, not the seeded step 30, handed over
    part = slice_episode(ep, planner.switch_step)
    labels = planner.segment_labels(part.length)
    assert labels.shape == (part.length, 6) and not np.any(labels[-1])
    np.testing.assert_allclose(labels[:-1], part.command[:-1], atol=1e-9)  # labels = what the expert sent
    # no ramp from rest: the expert's first command is already near its plateau speed
    speeds = np.linalg.norm(labels[:, :3], axis=1)
    assert speeds[0] > 0.5 * speeds.max()
