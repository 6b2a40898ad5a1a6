"""The harvest world: determinism, every crop, and the visibility metric on constructed cases."""
import numpy as np
import pytest

from harvest_view_planning.world.config import LightingConfig, SceneConfig
from harvest_view_planning.world.crops import CROP_NAMES, get_crop
from harvest_view_planning.errors import ConfigError, SceneError
from harvest_view_planning.common.geometry import axis_angle_to_matrix, look_at, matrix_to_quat
from harvest_view_planning.world.meshes import fruit_mesh, quad_mesh
from harvest_view_planning.world.scene import BodySpec, SceneSpec, generate_scene
from harvest_view_planning.world.world import HarvestWorld

TARGET = np.array([0.7, 0.0, 1.0])


def constructed_scene(with_leaf: bool) -> SceneSpec:
    crop = get_crop("orange")
    bodies = [BodySpec("target", "mesh", TARGET.copy(), np.array([0, 0, 0, 1.0]), (1.0, 0.5, 0.0, 1.0),
                       mesh=fruit_mesh(crop.radius_m, crop.length_m, crop.profile))]
    if with_leaf:
        # A 12 x 12 cm sheet 8 cm in front of the fruit, facing the camera (-x).
        r = axis_angle_to_matrix(np.array([0.0, 1, 0]), -np.pi / 2)
        bodies.append(BodySpec("leaf", "mesh", TARGET + [-0.08, 0, 0], matrix_to_quat(r), (0.2, 0.6, 0.2, 1.0),
                               mesh=quad_mesh(0.06, 0.06).double_sided()))
    return SceneSpec(seed=0, config=SceneConfig(crop="orange"), crop=crop, bodies=bodies, target_index=0,
                     lighting=LightingConfig(), cap_axis=np.array([-1.0, 0, 0]))


@pytest.fixture(scope="module")
def world():
    w = HarvestWorld(load_robot=False)
    yield w
    w.close()


def test_nothing_in_front_gives_full_visibility(world):
    world.build(constructed_scene(with_leaf=False))
    vis = world.visibility(look_at(TARGET + [-0.3, 0, 0], TARGET))
    assert vis.visible_fraction == pytest.approx(1.0)
    assert vis.in_frame and vis.ideal_view
    assert vis.distance_m == pytest.approx(0.3)
    assert vis.unoccluded_pixels > 300


def test_a_leaf_between_camera_and_target_hides_most_of_it(world):
    world.build(constructed_scene(with_leaf=True))
    vis = world.visibility(look_at(TARGET + [-0.3, 0, 0], TARGET))
    assert vis.visible_fraction < 0.5
    assert vis.in_frame and not vis.ideal_view


def test_target_half_outside_the_image_is_not_in_frame(world):
    world.build(constructed_scene(with_leaf=False))
    # Aim 21 deg (half the vertical field of view) above the target: its centre sits on the image edge.
    eye = TARGET + [-0.3, 0, 0]
    aim = TARGET + [0, 0, 0.3 * np.tan(np.radians(21.0))]
    vis = world.visibility(look_at(eye, aim))
    assert not vis.in_frame and not vis.ideal_view
    assert 0 < vis.unoccluded_pixels


def test_too_far_is_not_ideal(world):
    world.build(constructed_scene(with_leaf=False))
    vis = world.visibility(look_at(TARGET + [-0.9, 0, 0], TARGET))
    assert vis.visible_fraction == pytest.approx(1.0) and vis.in_frame and not vis.ideal_view


def scene_with_leaf_beside(offset_y_m: float) -> SceneSpec:
    """The orange with the 12 x 12 cm sheet slid ``offset_y_m`` sideways, so that only its edge
    hides a sliver of the fruit's side (from the camera 0.3 m away along -x)."""
    scene = constructed_scene(with_leaf=True)
    scene.bodies[1].position = TARGET + [-0.08, offset_y_m, 0]
    return scene


@pytest.mark.parametrize("scene, distance_m, band, ideal", [
    pytest.param(lambda: scene_with_leaf_beside(0.082), 0.3, (0.92, 0.94), False, id="visible_93"),
    pytest.param(lambda: scene_with_leaf_beside(0.085), 0.3, (0.96, 0.97), True, id="visible_96"),
    pytest.param(lambda: constructed_scene(with_leaf=False), 0.14, (1.0, 1.0), False, id="at_0.14m"),
    pytest.param(lambda: constructed_scene(with_leaf=False), 0.16, (1.0, 1.0), True, id="at_0.16m"),
    pytest.param(lambda: constructed_scene(with_leaf=False), 0.59, (1.0, 1.0), True, id="at_0.59m"),
    pytest.param(lambda: constructed_scene(with_leaf=False), 0.61, (1.0, 1.0), False, id="at_0.61m"),
])
def test_the_ideal_view_boundaries(world, scene, distance_m, band, ideal):
    """The success definition pinned on either side of each boundary of VisibilityConfig's
    defaults: 95 % visible, 0.15 m and 0.60 m from the fruit's centre (in frame throughout)."""
    world.build(scene())
    vis = world.visibility(look_at(TARGET + [-distance_m, 0, 0], TARGET))
    assert band[0] <= vis.visible_fraction <= band[1] and vis.in_frame, vis  # the case is what it says
    assert vis.distance_m == pytest.approx(distance_m)
    assert vis.ideal_view == ideal, vis


def test_sim_yaml_defines_the_ideal_view_as_the_code_does():
    """sim_node reads config/sim.yaml; the in-process runner uses VisibilityConfig's defaults."""
    from harvest_view_planning import CONFIG_DIR
    from harvest_view_planning.world.config import VisibilityConfig, load_config
    assert load_config(VisibilityConfig, CONFIG_DIR / "sim.yaml", "visibility") == VisibilityConfig()


def test_same_seed_gives_same_scene_and_same_pixels(world):
    a, b = generate_scene(11, SceneConfig(crop="tomato")), generate_scene(11, SceneConfig(crop="tomato"))
    assert a.summary() == b.summary()
    pose = look_at(a.target_position + 0.3 * a.cap_axis, a.target_position)
    world.build(a)
    fa = world.render(pose, 160, 120)
    world.build(b)
    fb = world.render(pose, 160, 120)
    np.testing.assert_array_equal(fa.rgb, fb.rgb)
    np.testing.assert_array_equal(fa.depth, fb.depth)
    c = generate_scene(12, SceneConfig(crop="tomato"))
    assert not np.allclose(c.target_position, a.target_position)


@pytest.mark.parametrize("crop", CROP_NAMES)
def test_every_crop_builds_and_renders(world, crop):
    scene = generate_scene(5, SceneConfig(crop=crop, occlusion="light"))
    assert 10 <= scene.counts["leaves"] <= 40
    world.build(scene)
    # From the far side (behind the plant's leaves, away from the occluders) the fruit shows.
    pose = look_at(scene.target_position + 0.3 * scene.cap_axis, scene.target_position)
    frame = world.render(pose, 128, 96)
    assert frame.rgb.shape == (96, 128, 3) and frame.rgb.dtype == np.uint8
    assert frame.depth.dtype == np.float32 and np.nanmin(frame.depth) > 0.09
    vis = world.visibility(pose)
    assert vis.unoccluded_pixels > 100  # the fruit would fill part of the view
    assert vis.in_frame


def test_depth_is_metric_along_the_optical_axis(world):
    world.build(constructed_scene(with_leaf=True))
    frame = world.render(look_at(TARGET + [-0.3, 0, 0], TARGET), 160, 120)
    centre = frame.depth[60, 80]
    assert centre == pytest.approx(0.22, abs=0.002)  # the sheet, 8 cm in front of the fruit
    assert np.isnan(frame.depth[0, 0])  # nothing there: no return


def test_bad_scene_config_names_the_value():
    with pytest.raises(ConfigError, match="durian"):
        SceneConfig(crop="durian")
    with pytest.raises(ConfigError, match="extreme"):
        SceneConfig(occlusion="extreme")
    with pytest.raises(ConfigError, match="n_leaves"):
        SceneConfig(n_leaves=80)
    with pytest.raises(SceneError, match="durian"):
        get_crop("durian")
