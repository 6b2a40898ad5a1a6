"""Episodes as bags, with a sourced workspace and no master."""
import hashlib
import json

import numpy as np
import pytest

from harvest_view_planning.cli import main
from harvest_view_planning.world.config import SceneConfig
from harvest_view_planning.episodes.dataset import DatasetError, load_episode, write_episode
from harvest_view_planning.episodes.episode import EpisodeRunner, RunnerConfig
from harvest_view_planning.planners.expert import ScriptedExpert
from harvest_view_planning.arm.motion import MotionExecutor
from harvest_view_planning.ros.bags import read_episode_bag, write_episode_bag


@pytest.fixture(scope="module")
def expert_episode(sim):
    runner = EpisodeRunner(sim, MotionExecutor(sim.kinematics), RunnerConfig(hold_steps=3))
    return runner.run(ScriptedExpert(), 7, SceneConfig(crop="tomato", occlusion="light"), viewpoint=1,
                      demonstrator="expert")


def test_bag_round_trip_keeps_lengths_and_values(expert_episode, tmp_path):
    ep = expert_episode
    assert ep.success
    path = write_episode_bag(tmp_path / "episode_0000.bag", ep)
    back = read_episode_bag(path)
    assert back.length == ep.length
    np.testing.assert_array_equal(back.rgb, ep.rgb)
    np.testing.assert_array_equal(np.isnan(back.depth), np.isnan(ep.depth))
    np.testing.assert_allclose(back.depth[np.isfinite(ep.depth)], ep.depth[np.isfinite(ep.depth)])
    np.testing.assert_allclose(back.camera_pose, ep.camera_pose, atol=1e-9)
    np.testing.assert_allclose(back.delta_pose, ep.delta_pose, atol=1e-9)
    np.testing.assert_allclose(back.command[:-1], ep.command[:-1], atol=1e-12)
    np.testing.assert_allclose(back.time_s, ep.time_s, atol=1e-6)
    assert back.metadata["seed"] == 7 and back.metadata["success"] is True
    # Converted from the bag or directly: the same training episode.
    a = load_episode(write_episode(tmp_path / "a" / "episode_0000.hdf5", ep))
    b = load_episode(write_episode(tmp_path / "b" / "episode_0000.hdf5", back))
    np.testing.assert_array_equal(a.images, b.images)
    np.testing.assert_allclose(a.action, b.action, atol=1e-6)
    np.testing.assert_allclose(a.delta_pose, b.delta_pose, atol=1e-6)


def test_corrupted_and_truncated_bags_are_named_and_the_rest_converted(expert_episode, tmp_path, capsys):
    bags = tmp_path / "bags"
    good = write_episode_bag(bags / "a_good.bag", expert_episode)
    (bags / "b_garbage.bag").write_bytes(b"#ROSBAG V2.0\n" + b"\x00" * 100)
    data = good.read_bytes()
    (bags / "c_truncated.bag").write_bytes(data[: len(data) // 2])
    with pytest.raises(DatasetError, match="b_garbage.bag"):
        read_episode_bag(bags / "b_garbage.bag")
    with pytest.raises(DatasetError, match="c_truncated.bag"):
        read_episode_bag(bags / "c_truncated.bag")
    assert main(["dataset", "convert", str(bags), "--out", str(tmp_path / "ds")]) == 0
    err = capsys.readouterr().err
    assert "b_garbage.bag" in err and "c_truncated.bag" in err and "converted 1 of 3" in err
    assert len(list((tmp_path / "ds").glob("episode_*.hdf5"))) == 1


def test_an_unclosed_active_bag_is_converted_from_a_reindexed_copy_marked_interrupted(expert_episode, tmp_path,
                                                                                       capsys):
    """What a killed writer leaves: the chunks so far, no index, no closing metadata."""
    bags = tmp_path / "bags"
    write_episode_bag(bags / "a_good.bag", expert_episode)
    whole = write_episode_bag(tmp_path / "whole.bag", expert_episode).read_bytes()
    killed = bags / "b_killed.bag.active"
    killed.write_bytes(whole[: int(len(whole) * 0.7)])
    (bags / "c_garbage.bag.active").write_bytes(b"#ROSBAG V2.0\n" + b"\x00" * 100)
    before = {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in bags.iterdir()}
    assert main(["dataset", "convert", str(bags), "--out", str(tmp_path / "ds"), "--json"]) == 0
    out, err = capsys.readouterr()
    summary = json.loads(out)
    assert summary["converted"] == 2 and summary["recovered"] == [str(killed)], summary
    assert f"recovered {killed}" in err
    assert "c_garbage.bag.active" in summary["errors"][0] and "rosbag reindex" in summary["errors"][0]
    assert {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in bags.iterdir()} == before  # untouched
    good, recovered = (load_episode(tmp_path / "ds" / f"episode_000{i}.hdf5") for i in (0, 1))
    assert good.metadata["success"] and "interrupted" not in good.metadata
    m = recovered.metadata
    assert m["interrupted"] and not m["success"] and m["recovered_from"] == "b_killed.bag.active", m
    assert 2 <= recovered.length < good.length  # the chunks written before the kill
    np.testing.assert_array_equal(recovered.images[:-1], good.images[: recovered.length - 1])


def test_hvp_collect_bags_writes_one_bag_per_episode_matching_its_hdf5(tmp_path):
    """The command line hands the ROS edge's bag writer to the core's collect (which never imports
    ros/): one bag per episode, the same frames and actions as the HDF5 beside it."""
    assert main(["collect", "--episodes", "1", "--seed", "5", "--bags", "--out", str(tmp_path)]) == 0
    from harvest_view_planning.episodes.dataset import uint16_to_rgbd
    ep = load_episode(tmp_path / "episode_0000.hdf5")
    back = read_episode_bag(tmp_path / "bags" / "episode_0000.bag")
    assert back.length == ep.length and ep.metadata["success"]
    np.testing.assert_array_equal(back.rgb, uint16_to_rgbd(ep.images)[0])


def test_collect_refuses_bags_without_a_writer(tmp_path):
    from harvest_view_planning.experiments.collect import CollectSpec, collect
    from harvest_view_planning.errors import HvpError
    with pytest.raises(HvpError, match="no bag writer"):
        collect(CollectSpec(episodes=1, out=tmp_path, bags=True), progress=False)
