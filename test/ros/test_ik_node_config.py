"""ik_node's one chain: base_frame -> camera_frame is what IK solves, tf is read along and the
twists are expressed in, however the parameters name it."""
import pytest

from harvest_view_planning.errors import ConfigError
from harvest_view_planning.ros.ik_node import IkNodeConfig


def test_the_node_frames_set_the_ik_chain_and_the_twist_frame():
    cfg = IkNodeConfig.from_params({"base_frame": "base", "camera_frame": "camera_link", "ik": {"restarts": 3}})
    assert (cfg.ik.base_frame, cfg.ik.tip_frame, cfg.ik.restarts) == ("base", "camera_link", 3)
    assert cfg.limits.camera_frame == "camera_link"


@pytest.mark.parametrize("params, match", [
    ({"camera_frame": "camera_link", "ik": {"tip_frame": "camera_color_optical_frame"}}, "ik/tip_frame"),
    ({"base_frame": "base", "ik": {"base_frame": "base_link"}}, "ik/base_frame"),
    ({"camera_frame": "camera_link", "limits": {"camera_frame": "camera_color_optical_frame"}}, "limits/camera_frame"),
])
def test_a_second_name_for_the_chain_that_differs_is_refused(params, match):
    with pytest.raises(ConfigError, match=match):
        IkNodeConfig.from_params(params)
