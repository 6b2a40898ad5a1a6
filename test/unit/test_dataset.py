import h5py
import numpy as np
import pytest

from harvest_view_planning.episodes.dataset import (DatasetError, actions_from_poses, dataset_info, jerk, load_dataset,
                                           load_episode, load_episodes, rgbd_to_uint16, smooth_poses, uint16_to_rgbd,
                                           write_episode)
from harvest_view_planning.episodes.episode import Episode
from harvest_view_planning.common.geometry import look_at
from harvest_view_planning.arm.motion import apply_delta, compose_view_action, delta_pose


def synthetic_episode(t_len=12, h=24, w=32, seed=0, success=True) -> Episode:
    rng = np.random.default_rng(seed)
    poses = [look_at(np.array([0.3, 0.0, 0.4]), np.array([0.8, 0.0, 0.4]))]
    for _ in range(t_len - 1):
        poses.append(compose_view_action(poses[-1], np.r_[rng.normal(0, 0.05, 3), rng.normal(0, 0.2, 3)], 0.1))
    poses = np.array(poses)
    dps = np.array([np.zeros(6)] + [delta_pose(poses[i - 1], poses[i]) for i in range(1, t_len)])
    depth = rng.uniform(0.2, 2.0, (t_len, h, w)).astype(np.float32)
    depth[:, 0, 0] = np.nan
    meta = {"seed": seed, "crop": "pepper", "success": success, "control_rate_hz": 10.0, "demonstrator": "test"}
    return Episode(meta, rng.integers(0, 255, (t_len, h, w, 3), dtype=np.uint8), depth, dps, poses,
                   rng.normal(size=(t_len, 6)), rng.normal(size=(t_len, 6)), np.ones(t_len, bool),
                   np.linspace(0, 1, t_len), np.arange(t_len) == t_len - 1, 0.1 * np.arange(t_len))


def test_smoothing_keeps_the_end_poses_and_lowers_jerk():
    ep = synthetic_episode(30)
    smoothed = smooth_poses(ep.camera_pose, 1.0)
    np.testing.assert_allclose(smoothed[0], ep.camera_pose[0], atol=1e-12)
    np.testing.assert_allclose(smoothed[-1], ep.camera_pose[-1], atol=1e-12)
    assert jerk(smoothed, 0.1) < 0.5 * jerk(ep.camera_pose, 0.1)


def test_actions_recomputed_from_poses_reproduce_the_poses():
    ep = synthetic_episode(10)
    a = actions_from_poses(ep.camera_pose, 0.1)
    assert a.shape == (10, 6) and not np.any(a[-1])
    for t in range(9):
        np.testing.assert_allclose(compose_view_action(ep.camera_pose[t], a[t], 0.1), ep.camera_pose[t + 1], atol=1e-9)
    np.testing.assert_allclose(apply_delta(ep.camera_pose[3], ep.delta_pose[4]), ep.camera_pose[4], atol=1e-9)


def test_rgbd_packing_round_trip():
    ep = synthetic_episode(3)
    rgb, depth = uint16_to_rgbd(rgbd_to_uint16(ep.rgb, ep.depth))
    np.testing.assert_array_equal(rgb, ep.rgb)
    np.testing.assert_allclose(depth[np.isfinite(ep.depth)], ep.depth[np.isfinite(ep.depth)], atol=5e-4)
    assert np.isnan(depth[:, 0, 0]).all()


def test_written_episode_has_the_act_layout_shapes_and_dtypes(tmp_path):
    path = write_episode(tmp_path / "episode_0000.hdf5", synthetic_episode(12), 16, 12)
    with h5py.File(path) as f:
        assert f["observations/images"].shape == (12, 12, 16, 4) and f["observations/images"].dtype == np.uint16
        assert f["observations/delta_pose"].shape == (12, 6) and f["observations/delta_pose"].dtype == np.float32
        assert f["action"].shape == (12, 6) and f["action"].dtype == np.float32
        assert f.attrs["image_width"] == 16 and f.attrs["crop"] == "pepper"
    data = load_episode(path)
    assert data.length == 12 and data.images.shape == (12, 12, 16, 4)


def test_failed_episodes_are_kept_but_excluded_from_training_by_default(tmp_path):
    write_episode(tmp_path / "episode_0000.hdf5", synthetic_episode(8, success=True))
    write_episode(tmp_path / "episode_0001.hdf5", synthetic_episode(8, seed=1, success=False))
    assert len(load_dataset(tmp_path)) == 1
    assert len(load_dataset(tmp_path, include_failed=True)) == 2
    info = dataset_info(tmp_path)
    assert info["episodes"] == 2 and info["success_rate"] == 0.5 and info["steps"] == 16


def test_a_folder_mixing_resolutions_is_refused_with_the_reason(tmp_path):
    write_episode(tmp_path / "episode_0000.hdf5", synthetic_episode(6, 24, 32))
    write_episode(tmp_path / "episode_0001.hdf5", synthetic_episode(6, 48, 64, seed=1))
    with pytest.raises(DatasetError, match="mixes image resolutions.*32x24.*64x48"):
        load_dataset(tmp_path)


def test_unreadable_files_name_the_file(tmp_path):
    bad = tmp_path / "episode_0000.hdf5"
    bad.write_bytes(b"not hdf5")
    with pytest.raises(DatasetError, match="episode_0000.hdf5"):
        load_episode(bad)
    with pytest.raises(DatasetError, match="no episode"):
        load_dataset(tmp_path / "empty") if (tmp_path / "empty").mkdir() is None else None


def test_bad_episode_files_are_each_named_and_skipped_or_refused_with_strict(tmp_path, damaged_dataset):
    bad = damaged_dataset(tmp_path, lambda i: synthetic_episode(8, seed=i))
    episodes, errors = load_episodes(tmp_path)
    assert [e.path.name for e in episodes] == ["episode_0000.hdf5", "episode_0004.hdf5"]
    assert [str(e).split(":")[0] for e in errors] == [str(tmp_path / n) for n in bad]
    assert "action has non-finite values (NaN or inf) at 1 of 8 steps, first at step 3" in str(errors[0])
    assert all("not a complete episode file" in str(e) for e in errors[1:]), errors
    for refuse in (lambda: load_episodes(tmp_path, strict=True), lambda: load_dataset(tmp_path)):
        with pytest.raises(DatasetError) as err:
            refuse()
        assert "3 of 5 episode files are bad" in str(err.value) and all(n in str(err.value) for n in bad)
    assert len(load_dataset(tmp_path, strict=False)) == 2
    info = dataset_info(tmp_path)
    assert info["episodes"] == 2 and len(info["skipped"]) == 3 and all(n in " ".join(info["skipped"]) for n in bad)
    for p in tmp_path.glob("episode_000[04].hdf5"):
        p.unlink()
    with pytest.raises(DatasetError, match="no usable episode: 3 of 3"):
        load_episodes(tmp_path)
