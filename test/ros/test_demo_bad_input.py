"""Bad input to the demo: no checkpoint, or one for other image sizes. planner_node refuses to
start with a message saying how to get one, and demo.launch ends at once instead of hanging."""
import pytest

from harvest_view_planning.act.policy import CheckpointError, ObservationError
from harvest_view_planning.errors import HvpError
from harvest_view_planning.ros.planner_node import PlannerNodeConfig, build_planner


def test_a_missing_checkpoint_says_how_to_get_one(tmp_path):
    with pytest.raises(CheckpointError) as err:
        build_planner(PlannerNodeConfig(checkpoint=str(tmp_path / "policy.pt")))
    msg = str(err.value)
    assert "policy.pt: checkpoint file not found" in msg
    assert "hvp train" in msg and "models/act_pepper.pt" in msg


def test_a_camera_of_another_aspect_is_refused_at_start_up():
    with pytest.raises(ObservationError) as err:
        build_planner(PlannerNodeConfig(image_width=848, image_height=480))
    msg = str(err.value)
    assert "cannot drive a 848x480 camera" in msg and "width:=640 height:=480" in msg and "hvp train" in msg
    assert build_planner(PlannerNodeConfig(image_width=320, image_height=240)).name == "act"  # 4:3 is resized


def test_demo_launch_without_a_checkpoint_fails_fast_with_the_message(tmp_path):
    from harvest_view_planning.ros.demo_ros import run_demo_launch
    with pytest.raises(HvpError) as err:
        run_demo_launch(tmp_path / "out", {"checkpoint": str(tmp_path / "missing.pt"), "episodes": 1, "width": 320,
                                           "height": 240}, private_master=True, echo=False, timeout_s=300)
    msg = str(err.value)
    assert "planner_node: cannot start" in msg and "missing.pt: checkpoint file not found" in msg
    assert "hvp train" in msg
    # The launch ended by itself when planner_node gave up; a hang would have been stopped at the
    # deadline and said so (how fast it ends belongs to make bench, not to a test).
    assert "ran past" not in msg
