"""hvp dataset export --format act: read back the way the original ACT code reads its data."""
import h5py
import numpy as np
import pytest
import torch

from harvest_view_planning.experiments.collect import CollectSpec, collect
from harvest_view_planning.episodes.dataset import DatasetError, load_dataset
from harvest_view_planning.experiments.export import export_act


def _act_norm_stats(dataset_dir, num_episodes):
    """tonyzhaozh/act utils.get_norm_stats, as it behaves: every episode stacked into one tensor."""
    qpos, action = [], []
    for i in range(num_episodes):
        with h5py.File(dataset_dir / f"episode_{i}.hdf5", "r") as root:
            qpos.append(torch.from_numpy(root["/observations/qpos"][()]))
            root["/observations/qvel"][()]
            action.append(torch.from_numpy(root["/action"][()]))
    qpos, action = torch.stack(qpos), torch.stack(action)  # fails unless all episodes share one length
    return {"action_mean": action.mean(dim=[0, 1]), "action_std": torch.clip(action.std(dim=[0, 1]), 1e-2, 10),
            "qpos_mean": qpos.mean(dim=[0, 1]), "qpos_std": torch.clip(qpos.std(dim=[0, 1]), 1e-2, 10)}


def _act_item(dataset_dir, episode_id, start_ts, camera_names):
    """tonyzhaozh/act utils.EpisodicDataset.__getitem__ at a given start step."""
    with h5py.File(dataset_dir / f"episode_{episode_id}.hdf5", "r") as root:
        is_sim = root.attrs["sim"]
        shape = root["/action"].shape
        qpos = root["/observations/qpos"][start_ts]
        images = np.stack([root[f"/observations/images/{c}"][start_ts] for c in camera_names], axis=0)
        action = root["/action"][start_ts:] if is_sim else root["/action"][max(0, start_ts - 1):]
    padded = np.zeros(shape, dtype=np.float32)
    padded[:len(action)] = action
    image = torch.einsum("k h w c -> k c h w", torch.from_numpy(images)) / 255.0
    return image, torch.from_numpy(qpos).float(), torch.from_numpy(padded)


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    out = tmp_path_factory.mktemp("demos")
    collect(CollectSpec(episodes=3, seed=0, crop="pepper", out=out), progress=False)
    return out


def test_exported_episodes_load_as_acts_loader_loads_them(demos, tmp_path):
    eps = load_dataset(demos)
    assert len({e.length for e in eps}) > 1  # episodes of different lengths: the padding is exercised
    summary = export_act([demos], tmp_path / "act", camera="wrist", progress=False)
    out = tmp_path / "act"
    n, length = summary["episodes"], summary["episode_len"]
    assert n == len(eps) and length == max(e.length for e in eps)
    stats = _act_norm_stats(out, n)
    assert stats["qpos_mean"].shape == (6,) and stats["action_mean"].shape == (6,)
    for i, ep in enumerate(eps):
        image, qpos, action = _act_item(out, i, 2, ["wrist"])
        assert image.shape == (1, 3) + ep.images.shape[1:3] and float(image.max()) <= 1.0
        np.testing.assert_array_equal((image[0].permute(1, 2, 0) * 255).round().byte().numpy(), ep.images[2, ..., :3])
        with h5py.File(ep.path, "r") as src:
            np.testing.assert_allclose(qpos.numpy(), src["observations/joints"][2], atol=1e-6)
        np.testing.assert_allclose(action[:ep.length - 2].numpy(), ep.action[2:], atol=1e-6)
        assert not action[ep.length - 2:].any()  # held still after the real end, then ACT's own padding
        with h5py.File(out / f"episode_{i}.hdf5", "r") as f:
            assert f.attrs["original_length"] == ep.length


def test_qpos_actions_are_the_next_joint_angles_and_a_used_folder_is_refused(demos, tmp_path):
    export_act([demos], tmp_path / "q", action="qpos", progress=False)
    with h5py.File(tmp_path / "q" / "episode_0.hdf5", "r") as f:
        qpos, action, qvel = f["observations/qpos"][()], f["action"][()], f["observations/qvel"][()]
    np.testing.assert_allclose(action[:-1], qpos[1:], atol=1e-6)
    np.testing.assert_allclose(qvel[:-1], np.diff(qpos, axis=0) * 10.0, atol=1e-9)
    with pytest.raises(DatasetError, match="already holds episode files"):
        export_act([demos], tmp_path / "q", progress=False)
    with pytest.raises(DatasetError, match="--action"):
        export_act([demos], tmp_path / "x", action="velocity", progress=False)


def test_hvp_dataset_export_writes_the_act_layout(demos, tmp_path, capsys):
    import json

    from harvest_view_planning.cli import main
    assert main(["dataset", "export", "--format", "act", "--data", str(demos), "--out", str(tmp_path / "e"),
                 "--camera", "top", "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["camera_names"] == ["top"] and printed["episodes"] == 3
    with h5py.File(tmp_path / "e" / "episode_2.hdf5", "r") as f:
        assert f["observations/images/top"].dtype == np.uint8 and f.attrs["sim"]
