import numpy as np
import pytest

from harvest_view_planning.errors import ConfigError
from harvest_view_planning.arm.motion import MotionLimits
from harvest_view_planning.planners.teleop import MOVE_KEYS, Teleop, TeleopConfig, help_text

LIN, ANG = 0.05, 0.25

# key -> expected twist (vx vy vz wx wy wz) at speed scale 1
EXPECTED = {
    "w": [0, 0, +LIN, 0, 0, 0], "s": [0, 0, -LIN, 0, 0, 0],
    "d": [+LIN, 0, 0, 0, 0, 0], "a": [-LIN, 0, 0, 0, 0, 0],
    "f": [0, +LIN, 0, 0, 0, 0], "r": [0, -LIN, 0, 0, 0, 0],
    "l": [0, 0, 0, 0, +ANG, 0], "j": [0, 0, 0, 0, -ANG, 0],
    "k": [0, 0, 0, +ANG, 0, 0], "i": [0, 0, 0, -ANG, 0, 0],
    "o": [0, 0, 0, 0, 0, +ANG], "u": [0, 0, 0, 0, 0, -ANG],
}


def test_config_defaults():
    cfg = TeleopConfig()
    assert (cfg.linear_step_mps, cfg.angular_step_rad_s, cfg.speed_factor) == (0.05, 0.25, 1.25)
    assert (cfg.min_speed_scale, cfg.max_speed_scale, cfg.duration_s) == (0.2, 2.0, 0.1)
    assert cfg.max_linear_speed_mps == MotionLimits().max_linear_speed_mps
    assert cfg.max_angular_speed_rad_s == MotionLimits().max_angular_speed_rad_s


@pytest.mark.parametrize("key", sorted(EXPECTED))
def test_each_move_key_drives_one_component_with_the_right_sign(key):
    ev = Teleop().press(key)
    assert ev.kind == "move" and ev.sends
    assert ev.twist.shape == (6,)
    np.testing.assert_allclose(ev.twist, EXPECTED[key], atol=1e-15)
    assert ev.step == 0


def test_the_key_map_is_complete():
    assert set(MOVE_KEYS) == set(EXPECTED)


@pytest.mark.parametrize("key", [" ", "x"])
def test_stop_sends_a_zero_twist(key):
    ev = Teleop().press(key)
    assert ev.kind == "stop" and ev.sends
    np.testing.assert_array_equal(ev.twist, np.zeros(6))


def test_speed_up_and_down_scale_the_twist():
    t = Teleop()
    ev = t.press("e")
    assert ev.kind == "speed" and ev.twist is None and not ev.sends
    assert t.speed_scale == pytest.approx(1.25)
    np.testing.assert_allclose(t.press("w").twist, [0, 0, LIN * 1.25, 0, 0, 0])
    np.testing.assert_allclose(t.press("l").twist, [0, 0, 0, 0, ANG * 1.25, 0])
    t.press("q")
    t.press("q")
    assert t.speed_scale == pytest.approx(0.8)
    np.testing.assert_allclose(t.press("d").twist, [LIN * 0.8, 0, 0, 0, 0, 0])


def test_speed_saturates_at_the_limits():
    t = Teleop()
    for _ in range(20):
        ev = t.press("e")
    assert t.speed_scale == pytest.approx(2.0) and "maximum" in ev.message
    for key in EXPECTED:
        tw = t.press(key).twist
        assert np.linalg.norm(tw[:3]) <= MotionLimits().max_linear_speed_mps
        assert np.linalg.norm(tw[3:]) <= MotionLimits().max_angular_speed_rad_s
    np.testing.assert_allclose(t.press("w").twist[2], 0.10)
    np.testing.assert_allclose(t.press("o").twist[5], 0.5)
    for _ in range(30):
        ev = t.press("q")
    assert t.speed_scale == pytest.approx(0.2) and "minimum" in ev.message
    np.testing.assert_allclose(t.press("s").twist[2], -LIN * 0.2)


def test_bigger_steps_are_capped_by_the_motion_limits():
    t = Teleop(TeleopConfig(linear_step_mps=0.08, angular_step_rad_s=0.1))
    assert t.config.top_speed_scale == pytest.approx(0.10 / 0.08)
    for _ in range(10):
        t.press("e")
    assert t.press("w").twist[2] <= 0.10 + 1e-12
    assert t.press("j").twist[4] == pytest.approx(-0.1 * 0.10 / 0.08)


def test_steps_count_moves_and_stops_only():
    t = Teleop()
    steps = [t.press(k).step for k in ["w", "d", "e", "?", "l", " ", "x"]]
    assert steps == [0, 1, None, None, 2, 3, 4]
    assert t.step == 5


@pytest.mark.parametrize("key,kind", [("\r", "done"), ("\n", "done"), ("\x7f", "discard"), ("z", "discard")])
def test_done_and_discard_end_the_episode(key, kind):
    t = Teleop()
    t.press("w")
    t.press("w")
    ev = t.press(key)
    assert ev.kind == kind and ev.twist is None and not ev.sends
    assert "2 step" in ev.message
    assert t.step == 0 and t.episodes == 1
    assert t.press("w").step == 0


@pytest.mark.parametrize("key", ["?", "W", "1", "\x1b[A", "\t", "p"])
def test_unknown_keys_send_nothing(key):
    t = Teleop()
    ev = t.press(key)
    assert ev.kind == "unknown" and ev.twist is None and ev.step is None and not ev.sends
    assert repr(key) in ev.message
    assert t.step == 0


def test_caps_lock_hint():
    assert "caps lock" in Teleop().press("W").message


@pytest.mark.parametrize("kwargs,word", [
    (dict(linear_step_mps=0.0), "linear_step_mps"),
    (dict(linear_step_mps=-0.05), "linear_step_mps"),
    (dict(angular_step_rad_s=float("nan")), "angular_step_rad_s"),
    (dict(linear_step_mps=0.2), "linear_step_mps"),
    (dict(angular_step_rad_s=0.6), "angular_step_rad_s"),
    (dict(speed_factor=1.0), "speed_factor"),
    (dict(speed_factor="fast"), "speed_factor"),
    (dict(min_speed_scale=3.0), "min_speed_scale"),
    (dict(initial_speed_scale=5.0), "initial_speed_scale"),
    (dict(duration_s=0.0), "duration_s"),
    (dict(duration_s=2.0), "duration_s"),
    (dict(max_linear_speed_mps=0.5), "max_linear_speed_mps"),
    (dict(max_angular_speed_rad_s=1.0), "max_angular_speed_rad_s"),
])
def test_config_validation_names_the_bad_value(kwargs, word):
    with pytest.raises(ConfigError, match=word):
        TeleopConfig(**kwargs)


def test_help_text_lists_every_key():
    text = help_text()
    for key in list(EXPECTED) + ["space", "e", "q", "Enter", "Backspace", "Ctrl-C"]:
        assert key in text
    assert "rqt_image_view /camera/color/image_raw" in text


def test_the_labels_match_the_motion_in_the_optical_frame():
    from harvest_view_planning.arm.motion import compose_view_action
    t = Teleop()

    def forward_after(key):
        return compose_view_action(np.eye(4), t.press(key).twist, 1.0)[:3, 2]

    assert forward_after("k")[1] < 0  # pitch up: the optical axis tilts to -y (up)
    assert forward_after("i")[1] > 0
    assert forward_after("l")[0] > 0  # yaw right: the optical axis turns to +x (right)
    assert forward_after("j")[0] < 0
    right = compose_view_action(np.eye(4), t.press("o").twist, 1.0)[:3, 0]
    assert right[1] > 0  # roll cw seen from behind: the right axis dips to +y (down)
