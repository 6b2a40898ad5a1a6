"""The RVP-style baseline's voxel map, information gain and ROI segmentation on constructed
scenes, and the planner through the episode runner."""
import numpy as np
import pytest

from harvest_view_planning.planners.rvp import RvpConfig, RvpPlanner, VoxelMap, fruit_mask

CFG = RvpConfig(voxel_m=0.01, map_size_m=0.4)


def _map() -> VoxelMap:
    return VoxelMap(np.zeros(3), CFG)


def _observe_wall(m: VoxelMap, x: float, times: int = 3) -> None:
    """A 10 x 10 cm wall at x, seen head-on from x = -0.19 (free space carved up to it)."""
    ys, zs = np.meshgrid(np.arange(-0.045, 0.05, 0.01), np.arange(-0.045, 0.05, 0.01))
    wall = np.stack([np.full(ys.size, x), ys.ravel(), zs.ravel()], -1)
    for _ in range(times):
        m.integrate(np.array([-0.19, 0.0, 0.0]), wall, wall, None)


def test_integration_carves_free_space_and_marks_hits():
    m = _map()
    _observe_wall(m, 0.05)
    hit, _ = m.index(np.array([[0.05, 0.0, 0.0]]))
    before, _ = m.index(np.array([[-0.05, 0.0, 0.0]]))
    behind, _ = m.index(np.array([[0.12, 0.0, 0.0]]))
    assert m.occupied().reshape(-1)[hit[0]] and m.probability.reshape(-1)[hit[0]] > 0.9
    assert m.free().reshape(-1)[before[0]] and m.probability.reshape(-1)[before[0]] < 0.3
    assert not m.observed.reshape(-1)[behind[0]]  # nothing seen behind the wall
    assert len(m.frontier()) > 0


def test_a_voxel_behind_a_wall_gains_nothing_an_unseen_roi_voxel_in_view_gains():
    m = _map()
    roi = np.array([0.12, 0.0, 0.0])  # unknown, behind where the wall will be
    kw = dict(weight_centre=roi, weight_radius=0.015, frontier_weight=0.0, unknown_block_prob=0.1)
    ray = np.array([[1.0, 0.0, 0.0]])
    origin = np.array([-0.19, 0.0, 0.0])
    # Unknown space ahead blocks a little (10 % per voxel): the far ROI gains little ...
    assert m.gain(origin, ray, 0.35, **kw) < 0.3
    # ... until the space in front is seen to be free (a ray that met nothing up to x = 0.09).
    m.integrate(origin, np.zeros((0, 3)), np.array([[0.09, 0.0, 0.0]]), None)
    open_gain = m.gain(origin, ray, 0.35, **kw)
    assert open_gain > 0.5  # unknown ROI voxels straight ahead: about 1 bit each, barely attenuated
    _observe_wall(m, 0.05)
    assert m.gain(origin, ray, 0.35, **kw) < 1e-3 * open_gain  # the wall blocks the ray
    # From the side, past the wall (through space seen to be free), the ROI is in view again.
    m.integrate(np.array([0.12, -0.19, 0.0]), np.zeros((0, 3)), np.array([[0.12, -0.03, 0.0]]), None)
    side = m.gain(np.array([0.12, -0.19, 0.0]), np.array([[0.0, 1.0, 0.0]]), 0.35, **kw)
    assert side > 0.5 * open_gain
    # Once observed (a surface seen just beyond them), they are known: no more gain.
    beyond = np.array([[0.12, 0.035, 0.0]])
    m.integrate(np.array([0.12, -0.19, 0.0]), beyond, beyond, None)
    assert m.gain(np.array([0.12, -0.19, 0.0]), np.array([[0.0, 1.0, 0.0]]), 0.35, **kw) < 0.1 * side


def test_fruit_colour_segmentation_keeps_the_fruit_and_drops_leaves():
    img = np.zeros((4, 4, 3), np.uint8)
    img[:2] = (200, 25, 15)  # a red pepper, lit
    img[2:] = (40, 110, 30)  # a leaf
    img[3, 3] = (90, 10, 8)  # the pepper in shade: same hue, darker
    mask = fruit_mask(img, (0.78, 0.09, 0.06), 14.0, 0.35, 0.12)
    assert mask[:2].all() and not mask[2].any() and mask[3, 3]


def test_config_rejects_a_map_too_large():
    with pytest.raises(Exception, match="too large"):
        RvpConfig(voxel_m=0.002, map_size_m=1.0)


class _Only:
    """Stands in for an object and answers only the attributes given; reading any other fails
    the test, naming it."""

    def __init__(self, label, **allowed):
        self._label, self._allowed = label, allowed

    def __getattr__(self, name):
        if name.startswith("_"):
            raise AttributeError(name)
        if name not in self._allowed:
            raise AssertionError(f"the RVP planner read privileged state: {self._label}.{name}")
        return self._allowed[name]


class _OnARealArm:
    """The planner as it would run on a real arm: at reset it sees the arm's kinematics and the
    camera's configuration, of the scene only the crop (nominal colour and size) and the seed;
    never the simulator's world or the fruit's position."""

    def __init__(self, planner):
        self.planner, self.name = planner, planner.name

    def reset(self, sim, reset):
        self.planner.reset(_Only("sim", kinematics=sim.kinematics, config=_Only("sim.config", camera=sim.config.camera)),
                           _Only("reset", scene=_Only("reset.scene", crop=reset.scene.crop, seed=reset.scene.seed)))

    def act(self, obs):
        return self.planner.act(obs)

    def done(self):
        return self.planner.done()


def test_rvp_through_the_runner_finds_the_ideal_view_with_only_what_a_real_arm_has(sim):
    """Test scene 1000006 (pepper, its viewpoint 6): a few planned views, the planner kept from
    the simulator's ground truth (the ACT planner's test does the same)."""
    from harvest_view_planning.world.sceneplan import ScenePlan
    from harvest_view_planning.episodes.episode import EpisodeRunner, RunnerConfig
    from harvest_view_planning.arm.motion import MotionExecutor
    seed, cfg, vp = ScenePlan(7, 0, "pepper", split="test").episode(6)
    runner = EpisodeRunner(sim, MotionExecutor(sim.kinematics), RunnerConfig(max_steps=300, record_images=False))
    planner = RvpPlanner()
    ep = runner.run(_OnARealArm(planner), seed, cfg, vp, 72, wrap_viewpoint=True)
    assert ep.success, ep.metadata
    assert planner.views >= 1 and planner.map.roi.any()
    # The ROI estimate lies near the true fruit (never shown to the planner).
    t_bw = np.linalg.inv(sim.robot.fk(np.zeros(6), "base_link", base="world"))
    target = (t_bw @ np.append(sim.world.scene.target_position, 1.0))[:3]
    assert np.linalg.norm(planner.roi_centre - target) < 0.05


def test_intrinsics_scale_to_the_work_size_as_the_renderer_would_make_them():
    from harvest_view_planning.world.camera import intrinsics
    from harvest_view_planning.planners.rvp import scale_intrinsics
    big, small = intrinsics(640, 480, 42.0), intrinsics(128, 96, 42.0)
    k = scale_intrinsics(big, 128, 96)
    assert (k.width, k.height) == (128, 96)
    assert np.allclose([k.fx, k.fy, k.cx, k.cy], [small.fx, small.fy, small.cx, small.cy])


def test_rvp_started_for_a_full_size_camera_finds_the_same_fruit(sim):
    """As planner_node starts it on a 640x480 camera (camera_info): the first view's ROI estimate
    matches the one from the 128x96 render, and images of another size are refused by name."""
    from harvest_view_planning.world.camera import camera_config_intrinsics
    from harvest_view_planning.world.sceneplan import ScenePlan
    from harvest_view_planning.episodes.episode import Observation
    seed, cfg, vp = ScenePlan(7, 0, "pepper", split="test").episode(6)
    reset = sim.reset(seed, cfg, vp, 72, wrap_viewpoint=True)
    pose = sim.kinematics.fk(sim.joints)  # base_link, as the runner and tf give it
    estimates = []
    for policy in (True, False):
        planner = RvpPlanner()
        with pytest.raises(ValueError, match="not started"):
            planner.act(Observation(np.zeros((96, 128, 3), np.uint8), np.zeros((96, 128), np.float32), np.zeros(6), 0,
                                    0.0, camera_pose=pose, joints=sim.joints))
        planner.begin(sim.kinematics, camera_config_intrinsics(sim.config.camera, policy=policy), reset.scene.crop, seed)
        frame = sim.render(policy_size=policy)
        planner.integrate(*planner._work_images(frame.rgb, frame.depth), pose)
        estimates.append(planner.roi_centre)
        if not policy:
            with pytest.raises(ValueError, match="640x480"):
                planner._work_images(np.zeros((96, 128, 3), np.uint8), np.zeros((96, 128), np.float32))
    assert np.linalg.norm(estimates[0] - estimates[1]) < 0.02
