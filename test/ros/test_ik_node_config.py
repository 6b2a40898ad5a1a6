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


def test_the_follow_watch_reads_its_section_and_must_outwait_a_motion_sent_late():
    """config/ik.yaml's follow section reaches the watch; a timeout no longer than a following
    arm may take to start a motion sent to it (start_lead + max_queue + max_lag: 0.45 s by
    default) would find it stopped, and is refused; 0 turns the watch off."""
    import yaml
    from harvest_view_planning import PACKAGE_ROOT
    shipped = yaml.safe_load((PACKAGE_ROOT / "config" / "ik.yaml").read_text())
    cfg = IkNodeConfig.from_params(shipped)
    assert (cfg.follow.timeout_s, cfg.follow.retry_s, cfg.follow.joint_states_timeout_s) == (1.0, 1.0, 0.5)
    assert IkNodeConfig.from_params({"follow": {"timeout_s": 0}}).follow.timeout_s == 0
    with pytest.raises(ConfigError, match=r"follow/timeout_s \(0.4 s\) must exceed .* \(0.45 s\)"):
        IkNodeConfig.from_params({"follow": {"timeout_s": 0.4}})
    with pytest.raises(ConfigError, match="must exceed"):
        IkNodeConfig.from_params({"queue": {"max_queue_s": 1.0}})
