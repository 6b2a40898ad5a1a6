"""Shared fixtures. Tests are split in tiers: unit/ (plain pytest, no ROS master), ros/ (a
sourced workspace, no master), rostest/ (launch files with their own master, via rostest)."""
from __future__ import annotations

import pytest

from harvest_view_planning.world.config import SceneConfig


@pytest.fixture(scope="session")
def sim():
    """One simulator for the session (building a PyBullet world costs ~50 ms, scenes ~1 s)."""
    from harvest_view_planning.world.sim import Simulator
    s = Simulator()
    yield s
    s.close()


@pytest.fixture
def pepper_scene(sim):
    """Scene 3 (train split), pepper, medium occlusion, at occluded viewpoint 0; reset for each
    test that asks, since the simulator is shared and other tests reset it to other scenes."""
    return sim.reset(3, SceneConfig(crop="pepper", occlusion="medium"), 0)


class _Payload:
    """Unpickling this calls open(marker, "w"): a torch file that runs code when loaded."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


@pytest.fixture
def malicious_torch_file(tmp_path):
    """``make(path, **fields) -> marker``: writes a torch file holding ``fields`` and a payload
    that creates ``marker`` if the file is ever unpickled with code allowed."""
    def make(path, **fields):
        import torch
        marker = tmp_path / f"{path.stem}_payload_ran"
        torch.save({**fields, "payload": _Payload(marker)}, path)
        return marker
    return make


def _write_damaged_folder(folder, make_episode):
    """Two good episodes (0 and 4) and three written by write_episode and then damaged: NaN
    actions (1), truncated to half (2), one byte of the compressed images flipped (3).
    ``make_episode(i)`` builds episode i; returns the bad files' names."""
    import h5py
    import numpy as np

    from harvest_view_planning.episodes.dataset import write_episode
    for i in (0, 4):
        write_episode(folder / f"episode_{i:04d}.hdf5", make_episode(i))
    nan = write_episode(folder / "episode_0001.hdf5", make_episode(1))
    with h5py.File(nan, "r+") as f:
        f["action"][3, 2] = np.nan
    cut = write_episode(folder / "episode_0002.hdf5", make_episode(2))
    cut.write_bytes(cut.read_bytes()[: cut.stat().st_size // 2])
    flip = write_episode(folder / "episode_0003.hdf5", make_episode(3))
    with h5py.File(flip, "r") as f:
        info = f["observations/images"].id.get_chunk_info(1)  # where step 1's gzip stream lies in the file
    data = bytearray(flip.read_bytes())
    data[info.byte_offset + info.size // 2] ^= 0xFF
    flip.write_bytes(bytes(data))
    return ["episode_0001.hdf5", "episode_0002.hdf5", "episode_0003.hdf5"]


@pytest.fixture
def damaged_dataset():
    """``make(folder, make_episode) -> bad names``: see :func:`_write_damaged_folder`."""
    return _write_damaged_folder
