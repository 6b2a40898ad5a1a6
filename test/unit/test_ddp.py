"""hvp train under torchrun: two CPU processes (gloo) train on halves of each batch and rank 0
writes the one checkpoint and the same files as a single process."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from test_act import TINY, tiny, write_dataset

from harvest_view_planning.act.policy import load_checkpoint
from harvest_view_planning.act.train import ChunkDataset, Ranks, train
from harvest_view_planning.episodes.dataset import load_dataset

HVP = Path(__file__).resolve().parents[2] / "scripts" / "hvp"


def test_a_rank_takes_its_slice_of_each_batch():
    assert [Ranks(r, 2).shard(16) for r in (0, 1)] == [slice(0, 8), slice(8, 16)]
    assert Ranks().shard(5) == slice(0, 5)


def test_two_cpu_ranks_train_like_one_process(tmp_path):
    data = write_dataset(tmp_path / "data", [8, 9, 7, 10, 6])
    settings = dict(val_fraction=0.3, val_every=3)
    one = train(data, tmp_path / "one", tiny(**settings), steps=6, seed=0, progress=False)
    cfg = tmp_path / "tiny.yaml"
    cfg.write_text("\n".join(f"{k}: {v}" for k, v in {**TINY, **settings}.items()) + "\n")
    # gloo on the loopback interface; one thread a rank, as the single process above
    env = {**os.environ, "OMP_NUM_THREADS": "1", "GLOO_SOCKET_IFNAME": "lo"}
    run = subprocess.run([sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
                          str(HVP), "train", "--data", str(data), "--out", str(tmp_path / "two"), "--config", str(cfg),
                          "--steps", "6", "--seed", "0", "--json"], env=env, capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-3000:]
    assert run.stdout.count("\n") == 1  # rank 0 alone reports
    two = json.loads((tmp_path / "two" / "metrics.json").read_text())
    assert two["world_size"] == 2 and two["distributed_backend"] == "gloo" and one["world_size"] == 1
    assert json.loads(run.stdout)["checkpoint"] == two["checkpoint"]
    assert sorted(p.name for p in (tmp_path / "two").iterdir()) == sorted(p.name for p in (tmp_path / "one").iterdir())
    assert two["train_episodes"] == one["train_episodes"] and two["batch_size"] == one["batch_size"]
    # the same batches (halves on each rank): BatchNorm's statistics over half a batch and each
    # rank's own latent noise make the difference
    assert two["history"]["train"][0]["loss"] == pytest.approx(one["history"]["train"][0]["loss"], rel=0.05)
    assert two["final_train"]["loss"] == pytest.approx(one["final_train"]["loss"], rel=0.1)
    assert two["final_val"]["loss"] == pytest.approx(one["final_val"]["loss"], rel=0.2)
    policy = load_checkpoint(tmp_path / "two" / "policy.pt")
    chunks = ChunkDataset(load_dataset(data), policy.config)
    with torch.no_grad():
        pred = policy.predict_action_chunk(chunks.batch(np.arange(4))["image"], torch.from_numpy(chunks.delta_pose[:4]))
    assert pred.shape == (4, policy.config.chunk_size, 6) and torch.isfinite(pred).all()


def test_two_cpu_ranks_train_the_done_head_alone(tmp_path):
    """trained_parts: done_head under torchrun: the frozen parameters are frozen before DDP wraps
    the policy (frozen after, DDP would wait for their gradients and fail on the second step)."""
    data = write_dataset(tmp_path / "data", [8, 9, 7, 10])
    settings = dict(val_fraction=0.0, done_head=True)
    train(data, tmp_path / "first", tiny(**settings), steps=2, seed=0, progress=False)
    cfg = tmp_path / "head.yaml"
    cfg.write_text("\n".join(f"{k}: {v}" for k, v in {**TINY, **settings, "trained_parts": "done_head"}.items()) + "\n")
    env = {**os.environ, "OMP_NUM_THREADS": "1", "GLOO_SOCKET_IFNAME": "lo"}
    run = subprocess.run([sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
                          str(HVP), "train", "--data", str(data), "--out", str(tmp_path / "two"), "--config", str(cfg),
                          "--init", str(tmp_path / "first" / "policy.pt"), "--steps", "3", "--seed", "0", "--json"],
                         env=env, capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-3000:]
    first = load_checkpoint(tmp_path / "first" / "policy.pt").state_dict()
    two = load_checkpoint(tmp_path / "two" / "policy.pt").state_dict()
    head = [k for k in first if ".done_head." in k]
    assert any(not torch.equal(first[k], two[k]) for k in head)
    assert not [k for k in first if k not in head and not torch.equal(first[k], two[k])]
