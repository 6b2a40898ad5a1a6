"""hvp probe / act/probe.py: what the live frame is worth to a policy on held-out demonstrations.

Synthetic episodes from test_act (tiny images whose bright block moves with the step, so frames
differ); tiny networks, so the file runs in seconds.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_act import TINY, make_episode, tiny, write_dataset  # noqa: E402 (test/unit is on sys.path)

from harvest_view_planning.act.policy import ACTPolicy, compute_stats  # noqa: E402
from harvest_view_planning.act.probe import _first_rows, demo_fit  # noqa: E402
from harvest_view_planning.act.train import ChunkDataset, train  # noqa: E402
from harvest_view_planning.episodes.dataset import load_dataset  # noqa: E402
from harvest_view_planning.errors import HvpError  # noqa: E402

torch.set_num_threads(1)


def chunks(tmp_path, lengths, config):
    return ChunkDataset(load_dataset(write_dataset(tmp_path, lengths)), config)


@pytest.fixture
def policy():
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    return ACTPolicy(tiny(), compute_stats(rng.normal(0, 0.01, (50, 6)), rng.normal(0, 0.05, (50, 6)))).eval()


def test_every_sample_is_paired_with_its_own_episodes_first_frame(tmp_path, policy):
    ds = chunks(tmp_path, [5, 7, 4], policy.config)
    first = _first_rows(ds)
    assert (ds.step[first] == 0).all() and (ds.episode[first] == ds.episode).all()
    assert sorted(set(first.tolist())) == [0, 5, 12]


def test_scores_samples_from_step_3_against_the_label_with_live_and_first_frames(tmp_path, policy):
    ds = chunks(tmp_path / "a", [6, 8], policy.config)
    fit = demo_fit(policy, ds, ds)
    assert fit["samples"] == (6 - 3) + (8 - 3) and fit["from_step"] == 3
    # the frames differ from the first (the block moves), and the network reads them
    assert fit["l1_first_frame"] != fit["l1_live"]
    assert fit["first_frame_minus_live"] == pytest.approx(fit["l1_first_frame"] - fit["l1_live"], abs=2e-4)
    assert fit["l1_image_only"] != fit["l1_live"]  # Δp zeroed changes what it is given
    # frames that never change: the first frame is the live one, so both score alike
    still = chunks(tmp_path / "b", [6, 8], policy.config)
    still.images[:] = still.images[0]
    same = demo_fit(policy, still, still)
    assert same["l1_first_frame"] == same["l1_live"]
    assert policy.training is False  # left as it was found


def test_the_dp_fit_is_exact_on_labels_linear_in_dp_and_is_made_on_the_fit_set(tmp_path, policy):
    ds = chunks(tmp_path / "a", [6, 8, 7], policy.config)
    ds.action[:, 0] = 2.0 * ds.delta_pose + 0.01  # labels that Δp alone says exactly
    assert demo_fit(policy, ds, ds)["l1_dp_linear"] < 1e-3
    other = chunks(tmp_path / "b", [6, 8, 7], policy.config)
    other.action[:, 0] = -3.0 * other.delta_pose  # fitted on another rule: no longer exact
    assert demo_fit(policy, ds, other)["l1_dp_linear"] > 0.1


def test_no_sample_past_the_first_steps_gives_none(tmp_path, policy):
    ds = chunks(tmp_path, [3, 2], policy.config)
    assert demo_fit(policy, ds, ds) is None


def test_hvp_train_records_it_and_hvp_probe_says_the_same_of_the_checkpoint(tmp_path, capsys):
    from harvest_view_planning.cli import main
    data = write_dataset(tmp_path / "data", [8, 9, 7, 8, 9, 6])
    m = train(data, tmp_path / "run", tiny(val_fraction=0.34, steps=6, val_every=3), seed=2, progress=False)
    fit = m["demo_fit"]
    assert fit is not None and fit["samples"] > 0
    assert json.loads((tmp_path / "run" / "metrics.json").read_text())["demo_fit"] == fit
    capsys.readouterr()
    assert main(["probe", str(tmp_path / "run" / "policy_last.pt"), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["val_episodes"] == m["episodes"]["val"] and out["fit_episodes"] == m["episodes"]["train"]
    for key, value in fit.items():
        assert out["demo_fit"][key] == pytest.approx(value, abs=2e-3), key
    assert main(["probe", str(tmp_path / "run" / "policy_last.pt")]) == 0
    assert "first frame" in capsys.readouterr().out


def test_hvp_probe_names_missing_episodes_and_a_bad_count(tmp_path, capsys):
    from harvest_view_planning.act.train import probe_checkpoint
    from harvest_view_planning.cli import main
    data = write_dataset(tmp_path / "data", [8, 9, 7])
    train(data, tmp_path / "run", tiny(val_fraction=0.34, steps=2, val_every=2), progress=False)
    (tmp_path / "elsewhere").mkdir()
    with pytest.raises(HvpError, match="not found under .*elsewhere.*--data"):
        probe_checkpoint(tmp_path / "run" / "policy_last.pt", [str(tmp_path / "elsewhere")])
    assert main(["probe", str(tmp_path / "run" / "policy_last.pt"), "--fit-episodes", "0"]) != 0
    assert "--fit-episodes" in capsys.readouterr().err
