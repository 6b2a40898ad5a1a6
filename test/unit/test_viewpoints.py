import numpy as np
import pytest

from harvest_view_planning.world.config import TEST_SEED_OFFSET, SceneConfig
from harvest_view_planning.errors import SceneError
from harvest_view_planning.arm.robot import BASE_FRAME
from harvest_view_planning.world.viewpoints import cap_directions, scene_seed, split_of


def test_initial_viewpoints_are_occluded_reachable_and_aimed(sim, pepper_scene):
    assert len(sim.viewpoints) >= 5
    t_world_base = sim.robot.fk(np.zeros(6), BASE_FRAME, base="world")
    target = pepper_scene.scene.target_position
    for vp in sim.viewpoints:
        assert vp.visible_fraction < sim.config.viewpoints.max_visible_fraction
        vis = sim.world.visibility(vp.pose_world)
        assert vis.visible_fraction == pytest.approx(vp.visible_fraction)
        # Reachable: the IK joints put the camera on the viewpoint.
        reached = t_world_base @ sim.kinematics.fk(vp.joints)
        np.testing.assert_allclose(reached, vp.pose_world, atol=1e-4)
        # Aimed at the target.
        to_target = (target - vp.pose_world[:3, 3]) / np.linalg.norm(target - vp.pose_world[:3, 3])
        assert to_target @ vp.pose_world[:3, 2] > 0.9999


def test_reset_puts_the_arm_at_the_viewpoint(sim, pepper_scene):
    vp = pepper_scene.viewpoint
    np.testing.assert_allclose(sim.camera_pose_world(), vp.pose_world, atol=1e-4)
    assert pepper_scene.visibility.visible_fraction < 0.6


def test_viewpoint_density_changes_the_lattice(sim):
    res50 = sim.reset(4, SceneConfig(), 0, density=50)
    res72 = sim.reset(4, SceneConfig(), 0, density=72)
    assert res50.n_viewpoints != res72.n_viewpoints or not np.allclose(res50.joints, res72.joints)


def test_cap_directions_are_unit_and_inside_the_cap():
    axis = np.array([-1.0, 0.0, 0.2]) / np.linalg.norm([-1.0, 0.0, 0.2])
    d = cap_directions(50, axis, 50.0)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0)
    assert np.all(d @ axis >= np.cos(np.radians(50.0)) - 1e-9)


def test_splits_never_overlap():
    train = {scene_seed("train", i) for i in range(1000)}
    test = {scene_seed("test", i) for i in range(1000)}
    assert not train & test
    assert all(split_of(s) == "train" for s in train) and all(split_of(s) == "test" for s in test)
    assert scene_seed("test", 0) == TEST_SEED_OFFSET
    with pytest.raises(SceneError):
        scene_seed("validation", 0)


def test_bad_reset_keeps_the_current_scene(sim, pepper_scene):
    sim.reset(3, SceneConfig(crop="pepper", occlusion="medium"), 0)
    before = sim.world.scene.summary(), sim.joints
    with pytest.raises(SceneError, match="index 999"):
        sim.reset(6, SceneConfig(crop="apple"), 999)
    assert sim.world.scene.summary() == before[0]
    np.testing.assert_allclose(sim.joints, before[1])
    with pytest.raises(SceneError):
        sim.reset(-1, SceneConfig(), 0)
