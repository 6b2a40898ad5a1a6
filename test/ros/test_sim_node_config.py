"""sim_node's plants that move: its parameters say what moves, how far and when, for every scene
it builds, and a size out of range is refused by name before any scene is built."""
import pytest

from harvest_view_planning.errors import ConfigError
from harvest_view_planning.ros.sim_node import SimNodeConfig


def test_every_scene_gets_the_disturbance_its_parameters_give():
    cfg = SimNodeConfig.from_params({"disturbance": "offset", "disturbance_m": 0.06, "offset_start_s": 1.0})
    scene = cfg.scene_config("tomato", "heavy")
    assert (scene.crop, scene.occlusion, scene.disturbance) == ("tomato", "heavy", "offset")
    assert (scene.target_offset_m, scene.sway_amplitude_m, scene.offset_start_s) == (0.06, 0.06, 1.0)
    default = SimNodeConfig.from_params({"disturbance": "sway"}).scene_config("pepper", "medium")
    assert (default.sway_amplitude_m, default.offset_start_s) == (0.03, 0.1)


@pytest.mark.parametrize("params, match", [({"disturbance_m": 0.5}, "0.5"), ({"offset_start_s": -1}, "offset_start_s"),
                                           ({"disturbance": "earthquake"}, "earthquake")])
def test_a_disturbance_out_of_range_is_refused_by_name(params, match):
    with pytest.raises(ConfigError, match=match):
        SimNodeConfig.from_params(params)
