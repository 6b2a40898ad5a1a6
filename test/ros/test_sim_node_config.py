"""sim_node's plants that move: its parameters say what moves, how far and when, for every scene
it builds, and a size out of range is refused by name before any scene is built."""
import pytest

from harvest_view_planning.errors import ConfigError
from harvest_view_planning.ros.sim_node import SimNodeConfig


def test_every_scene_gets_the_disturbance_its_parameters_give():
    cfg = SimNodeConfig.from_params({"disturbance": "offset", "disturbance_m": 0.06, "offset_start_s": 1.0})
    scene = cfg.scene_config("tomato", "heavy", 5)
    assert (scene.crop, scene.occlusion, scene.disturbance) == ("tomato", "heavy", "offset")
    assert (scene.target_offset_m, scene.sway_amplitude_m, scene.offset_start_s) == (0.06, 0.06, 1.0)
    default = SimNodeConfig.from_params({"disturbance": "sway"}).scene_config("pepper", "medium", 5)
    assert (default.sway_amplitude_m, default.offset_start_s) == (0.03, 0.1)


def test_a_range_of_drift_starts_gives_each_reset_its_seeds_start_as_hvp_evaluate_does():
    from harvest_view_planning.world.sceneplan import ScenePlan
    plan = ScenePlan(6, 0, "pepper", "light", "val", "offset", 0.06, (0.1, 1.5))
    for params in ({"offset_start_s": "0.1:1.5"}, {"offset_start_s": [0.1, 1.5]}):  # roslaunch's string, a YAML list
        cfg = SimNodeConfig.from_params({"disturbance": "offset", "disturbance_m": 0.06, **params})
        for i in range(6):
            seed, planned, _ = plan.episode(i)
            assert cfg.scene_config("pepper", "light", seed).offset_start_s == planned.offset_start_s
    assert len({plan.episode(i)[1].offset_start_s for i in range(6)}) > 1


@pytest.mark.parametrize("params, match", [({"disturbance_m": 0.5}, "0.5"), ({"offset_start_s": -1}, "offset_start_s"),
                                           ({"offset_start_s": "1.5:0.1"}, "lo <= hi"), ({"offset_start_s": "soon"}, "soon"),
                                           ({"disturbance": "earthquake"}, "earthquake")])
def test_a_disturbance_out_of_range_is_refused_by_name(params, match):
    with pytest.raises(ConfigError, match=match):
        SimNodeConfig.from_params(params)
