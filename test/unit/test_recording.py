import os

import pytest

from harvest_view_planning.common.recording import EpisodeNameError, check_episode_name, free_bag_path, publish_bag


@pytest.mark.parametrize("name", ["../escape_rel", "/tmp/abs", "a/b", "a\\b", "..", ".", ".hidden", "", "x\x00y",
                                  "x" * 201])
def test_names_that_are_not_plain_file_names_are_refused(name):
    with pytest.raises(EpisodeNameError):
        check_episode_name(name)


def test_plain_names_pass_and_lose_a_bag_suffix():
    assert check_episode_name("episode_3") == "episode_3"
    assert check_episode_name("run.v2.bag") == "run.v2"


def test_a_taken_name_gets_the_first_free_suffix(tmp_path):
    assert free_bag_path(tmp_path, "ep") == tmp_path / "ep.bag"
    (tmp_path / "ep.bag").write_bytes(b"old")
    (tmp_path / "ep_1.bag.active").write_bytes(b"being written")
    assert free_bag_path(tmp_path, "ep") == tmp_path / "ep_2.bag"


def test_publishing_never_replaces_a_file(tmp_path):
    (tmp_path / "ep.bag").write_bytes(b"old")
    active = tmp_path / "ep.bag.active"
    active.write_bytes(b"new")
    final = publish_bag(active, tmp_path / "ep.bag")
    assert final == tmp_path / "ep_1.bag"
    assert (tmp_path / "ep.bag").read_bytes() == b"old" and final.read_bytes() == b"new"
    assert not active.exists()
    assert sorted(os.listdir(tmp_path)) == ["ep.bag", "ep_1.bag"]
