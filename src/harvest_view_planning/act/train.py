"""Training of the ACT policy (``hvp train``).

Successful episodes of a dataset folder are split *by episode* into train and validation
(``val_fraction``, seeded). A sample is (image_t, Δp_t, actions[t : t+k]) with the chunk
zero-padded past the episode end and an ``is_pad`` mask, so episodes of any length mix. AdamW
with its own learning rate for the backbone; the validation loss is evaluated every
``val_every`` steps and the best checkpoint kept at ``out/policy.pt`` (the last step's at
``out/policy_last.pt``, for selection by rollouts on validation scenes); ``out/loss.png`` plots
train and validation L1 and KL, ``out/metrics.json`` records the run. For a given seed a CPU run
is deterministic (seeded torch and numpy generators, deterministic algorithms).

Under ``torchrun --nproc_per_node N`` (gloo on CPU, nccl on CUDA, one GPU a process) each step's
batch is split across the N ranks: every rank draws the same batch from the same seeded sampler
and augmentation stream and trains on its slice, DistributedDataParallel averages the gradients,
so a step sees the single-process batch. Rank 0 alone validates and writes the checkpoints, the
plot and metrics.json (the logged training losses are averaged over the ranks).
"""
from __future__ import annotations

import argparse
import contextlib
import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from ..world.config import load_config
from ..episodes.dataset import DatasetError, EpisodeData, check_one_resolution, load_episodes, trainable
from ..errors import ConfigError, HvpError
from ..common.jsonio import info, print_json
from .config import ACTConfig, CHECKPOINT_NAME
from .policy import ACTPolicy, compute_stats, images_to_input, save_checkpoint
from .probe import demo_fit, describe

LOSS_PLOT_NAME = "loss.png"
LAST_CHECKPOINT_NAME = "policy_last.pt"
#: With act.ema_decay, the last step's own weights beside the average (what the run would have
#: written without it: the same random draws, so a paired control on the same data and seed).
LAST_TRAINED_NAME = "policy_last_trained.pt"
METRICS_NAME = "metrics.json"


# --------------------------------------------------------------------------- samples
def _resize_images(images: np.ndarray, width: int, height: int) -> np.ndarray:
    """(T, H, W, 4) uint16 -> (T, height, width, 4), each frame as the policy resizes what it
    sees (:func:`images.resize_rgbd`: colour by area, depth nearest)."""
    from ..common.images import resize_rgbd
    out = np.empty((len(images), height, width, 4), images.dtype)
    for i, im in enumerate(images):
        out[i, ..., :3], out[i, ..., 3] = resize_rgbd(np.ascontiguousarray(im[..., :3]),
                                                      np.ascontiguousarray(im[..., 3]), width, height)
    return out


class ChunkDataset:
    """Every (episode, step) sample of some episodes, held in memory.

    Attributes (N = total steps):
        images (N, H, W, 4) uint16; delta_pose (N, 6); action (N, k, 6), zero past the episode
        end; is_pad (N, k) bool, True there (and everywhere in a DAgger episode when
        ``dagger_action_labels`` is off: it then trains the done head only); done (N,) float32, 1 where the observed view is
        ideal (ground truth; 0 for episodes recorded without it) and, with ``done_min_visible``,
        at least that visible; visible (N,) float32, the target's visible fraction (NaN for
        episodes recorded without it); target (N, 3) float32, where the target is (episodes/targets.py,
        with ``target_weight``; NaN rows where the scene cannot be generated again; none without it)
        and target_scale (3,), the scale of its columns that :meth:`batch` divides by (their std over
        this set's known rows: a validation set takes the training set's); episode (N,) and step (N,) indices; previous (N,), the index of the
        sample one step before in the same episode (the sample itself at an episode's first step).
    """

    def __init__(self, episodes: list[EpisodeData], config: ACTConfig):
        self.config = config
        k = config.chunk_size
        cw, ch = config.image_width, config.image_height
        images, dps, actions, pads, ep_idx, steps, dones, seens, wheres = [], [], [], [], [], [], [], [], []
        for i, ep in enumerate(episodes):
            t_len = ep.length
            imgs = ep.images
            h, w = imgs.shape[1:3]
            if (h, w) != (ch, cw):
                if h * cw != w * ch:
                    raise ConfigError(f"{ep.path}: images are {w}x{h} but the policy is {cw}x{ch} "
                                      f"(act.image_width x act.image_height): the aspect ratios differ")
                imgs = _resize_images(imgs, cw, ch)
            padded = np.zeros((t_len + k - 1, 6), np.float32)
            padded[:t_len] = ep.action
            offsets = np.arange(t_len)[:, None] + np.arange(k)[None, :]  # (T, k) step index of each chunk entry
            images.append(imgs)
            dps.append(ep.delta_pose.astype(np.float32))
            actions.append(padded[offsets])  # (T, k, 6)
            pad = offsets >= t_len  # (T, k)
            if not config.dagger_action_labels and ep.metadata.get("expert_labels_every_step"):
                pad = np.ones_like(pad)  # a DAgger episode teaches the done head only
            pads.append(pad)
            ep_idx.append(np.full(t_len, i))
            steps.append(np.arange(t_len))
            done = np.zeros(t_len, bool) if ep.ideal_view is None else ep.ideal_view.astype(bool)
            if config.done_min_visible > 0 and ep.visible_fraction is not None:
                done &= ep.visible_fraction >= config.done_min_visible  # a stricter label: stop well inside
            dones.append(done.astype(np.float32))
            seens.append(np.full(t_len, np.nan, np.float32) if ep.visible_fraction is None
                         else np.asarray(ep.visible_fraction, np.float32))
            if config.target_weight > 0:
                wheres.append(_target_rows(ep))
        empty = len(episodes) == 0
        self.images = np.zeros((0, ch, cw, 4), np.uint16) if empty else np.concatenate(images)
        self.delta_pose = np.zeros((0, 6), np.float32) if empty else np.concatenate(dps)
        self.action = np.zeros((0, k, 6), np.float32) if empty else np.concatenate(actions)
        self.is_pad = np.zeros((0, k), bool) if empty else np.concatenate(pads)
        self.episode = np.zeros(0, int) if empty else np.concatenate(ep_idx)
        self.step = np.zeros(0, int) if empty else np.concatenate(steps)
        self.previous = np.arange(len(self.step)) - (self.step > 0)  # one row back, except at step 0
        self.done = np.zeros(0, np.float32) if empty else np.concatenate(dones)
        self.visible = np.zeros(0, np.float32) if empty else np.concatenate(seens)
        self.target = np.zeros((0, 3), np.float32) if not wheres else np.concatenate(wheres)
        known = self.target[np.isfinite(self.target).all(axis=1)]
        self.target_scale = known.std(axis=0).clip(1e-3) if len(known) > 1 else np.ones(3)

    def __len__(self) -> int:
        return len(self.delta_pose)

    def batch(self, indices: np.ndarray, device: torch.device | str = "cpu",
              augment: np.random.Generator | None = None, dp_std: np.ndarray | None = None) -> dict[str, torch.Tensor]:
        """The samples at ``indices`` as the tensors ``ACTPolicy.forward`` takes; with
        ``augment`` (a seeded generator, training only) the config's augmentation is applied:
        image shift, colour and depth jitter, Δp dropout and noise (``dp_std``: Δp's std)."""
        idx = np.asarray(indices)
        image = images_to_input(self.images[idx], self.config)  # (B, 4, H, W)
        if self.config.previous_frame:  # and the frame before, as select_action stacks them
            image = np.concatenate([image, images_to_input(self.images[self.previous[idx]], self.config)], axis=1)
        dp = self.delta_pose[idx].copy()  # (B, 6)
        if augment is not None:
            image = augment_images(image, self.config, augment)
            dp = augment_delta_pose(dp, self.config, augment, dp_std)
        return {
            "image": torch.from_numpy(image).to(device),  # (B, C, H, W): C = 4, or 8 with previous_frame
            "delta_pose": torch.from_numpy(dp).to(device),  # (B, 6)
            "action": torch.from_numpy(self.action[idx]).to(device),  # (B, k, 6)
            "action_is_pad": torch.from_numpy(self.is_pad[idx]).to(device),  # (B, k)
            "done": torch.from_numpy(self.done[idx]).to(device),  # (B,)
            "visible": torch.from_numpy(self.visible[idx]).to(device),  # (B,), NaN where unknown
            **({"target": torch.from_numpy((self.target[idx] / self.target_scale).astype(np.float32)).to(device)}
               if len(self.target) else {}),  # (B, 3), NaN rows where unknown
        }


def _target_rows(ep: EpisodeData) -> np.ndarray:
    """(T, 3) the target head's labels of one episode (episodes/targets.py), NaN where its scene
    or poses are not in the file."""
    from ..episodes.targets import TargetLabelError, target_labels
    if ep.camera_pose is None or ep.time_s is None:
        return np.full((ep.length, 3), np.nan, np.float32)
    try:
        return target_labels(ep.metadata, ep.camera_pose, ep.time_s)
    except TargetLabelError:
        return np.full((ep.length, 3), np.nan, np.float32)


def augment_images(x: np.ndarray, config: ACTConfig, rng: np.random.Generator) -> np.ndarray:
    """(B, 4m, H, W) network inputs (m RGB-D frames per sample) -> augmented copies: a random
    shift of up to ``augment_shift_px`` (edges replicated), brightness/contrast jitter of the
    colour channels, depth scale jitter and Gaussian depth noise on pixels with a return; the
    frames of one sample get the same shift, jitter and scale (one camera). Values stay in [0, 1]."""
    x = np.array(x, dtype=np.float32, copy=True)
    b, c_in, h, w = x.shape
    s = config.augment_shift_px
    if s > 0:
        padded = np.pad(x, ((0, 0), (0, 0), (s, s), (s, s)), mode="edge")
        dy, dx = rng.integers(0, 2 * s + 1, size=(2, b))
        for i in range(b):
            x[i] = padded[i, :, dy[i]:dy[i] + h, dx[i]:dx[i] + w]
    x = x.reshape(b, c_in // 4, 4, h, w)  # (B, m, 4, H, W): a view, so the edits below reach x
    c = config.augment_colour
    if c > 0:
        gain = rng.uniform(1 - c, 1 + c, size=(b, 1, 1, 1, 1)).astype(np.float32)
        offset = rng.uniform(-c / 5, c / 5, size=(b, 1, 3, 1, 1)).astype(np.float32)  # per channel: a colour cast
        x[:, :, :3] = np.clip(x[:, :, :3] * gain + offset, 0.0, 1.0)
    n = config.augment_depth_noise_m
    if n > 0:
        d = x[:, :, 3]
        valid = d > 0
        scale = rng.uniform(0.99, 1.01, size=(b, 1, 1, 1)).astype(np.float32)
        noisy = d * scale + rng.normal(0.0, n / config.max_depth_m, size=d.shape).astype(np.float32)
        x[:, :, 3] = np.where(valid, np.clip(noisy, 1e-6, 1.0), 0.0)
    return x.reshape(b, c_in, h, w)


def augment_delta_pose(dp: np.ndarray, config: ACTConfig, rng: np.random.Generator,
                       dp_std: np.ndarray | None) -> np.ndarray:
    """(B, 6) Δp -> Gaussian noise of ``delta_pose_noise`` x its std, then each sample zeroed
    with probability ``delta_pose_dropout`` (as the zero-dp ablation and a refused step show it)."""
    dp = np.array(dp, dtype=np.float32, copy=True)
    if config.delta_pose_noise > 0 and dp_std is not None:
        dp += (rng.standard_normal(dp.shape) * config.delta_pose_noise * np.asarray(dp_std)).astype(np.float32)
    if config.delta_pose_dropout > 0:
        dp[rng.random(len(dp)) < config.delta_pose_dropout] = 0.0
    return dp


def split_episodes(n: int, val_fraction: float, rng: np.random.Generator) -> tuple[list[int], list[int]]:
    """Indices of the train and validation episodes; at least one of each when ``n >= 2`` and
    ``val_fraction > 0``."""
    order = rng.permutation(n)
    n_val = 0 if val_fraction <= 0 or n < 2 else int(np.clip(round(val_fraction * n), 1, n - 1))
    return sorted(order[n_val:].tolist()), sorted(order[:n_val].tolist())


class _BatchSampler:
    """Shuffled passes over the samples, drawn from a seeded generator."""

    def __init__(self, n: int, batch_size: int, rng: np.random.Generator):
        self.n, self.batch_size, self.rng = n, min(batch_size, n), rng
        self._order = np.zeros(0, int)

    def next(self) -> np.ndarray:
        if len(self._order) < self.batch_size:
            self._order = np.concatenate([self._order, self.rng.permutation(self.n)])
        out, self._order = self._order[: self.batch_size], self._order[self.batch_size:]
        return out


# --------------------------------------------------------------------------- helpers
@contextlib.contextmanager
def _deterministic():
    prev = torch.are_deterministic_algorithms_enabled()
    prev_warn = torch.is_deterministic_algorithms_warn_only_enabled()
    prev_bench = torch.backends.cudnn.benchmark
    torch.use_deterministic_algorithms(True, warn_only=True)
    torch.backends.cudnn.benchmark = False
    try:
        yield
    finally:
        torch.use_deterministic_algorithms(prev, warn_only=prev_warn)
        torch.backends.cudnn.benchmark = prev_bench


@dataclass(frozen=True)
class Ranks:
    """This process's place in a torchrun job (one process: rank 0 of 1)."""

    rank: int = 0
    world: int = 1
    backend: str | None = None  # gloo or nccl when distributed

    def shard(self, n: int) -> slice:
        """This rank's part of a batch of ``n`` samples."""
        return slice(self.rank * n // self.world, (self.rank + 1) * n // self.world)


def join_ranks(device) -> tuple[Ranks, torch.device]:
    """The process group torchrun describes (WORLD_SIZE, RANK, LOCAL_RANK in the environment),
    joined, and this rank's device: ``cuda:LOCAL_RANK`` with nccl when training on CUDA, the CPU
    with gloo otherwise. Without torchrun: rank 0 of 1 on ``device``."""
    import os
    dev = _resolve_device(device)
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return Ranks(), dev
    import torch.distributed as dist
    if dev.type == "cuda":
        dev = torch.device("cuda", int(os.environ.get("LOCAL_RANK", "0")))
        torch.cuda.set_device(dev)
    backend = "nccl" if dev.type == "cuda" else "gloo"
    if not dist.is_initialized():
        dist.init_process_group(backend)
    return Ranks(dist.get_rank(), dist.get_world_size(), backend), dev


def _mean_over_ranks(parts: dict, ranks: Ranks, device: torch.device) -> dict:
    """The loss parts of a step averaged over the ranks (each computed them on its slice)."""
    if ranks.world == 1:
        return parts
    import torch.distributed as dist
    keys = sorted(parts)
    values = torch.tensor([parts[k] for k in keys], dtype=torch.float64, device=device)
    dist.all_reduce(values)
    return {k: float(v) / ranks.world for k, v in zip(keys, values.tolist())}


def _resolve_device(device) -> torch.device:
    if device is None:
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError) as err:
        raise ConfigError(f"unknown device {device!r}: {err}") from err
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise ConfigError(f"device {device!r} asked for but CUDA is not available")
    return dev


def evaluate(policy: ACTPolicy, data: ChunkDataset, batch_size: int, seed: int,
             device: torch.device) -> dict[str, float]:
    """Validation loss over every sample of ``data``, in eval mode. z is sampled as in training,
    from a generator seeded with ``seed`` that leaves the training stream untouched; ``l1_infer``
    is the L1 with z = 0, as deployed."""
    was_training = policy.training
    policy.eval()
    devices = [device.index if device.index is not None else torch.cuda.current_device()] if device.type == "cuda" else []
    sums = {"l1": 0.0, "kl": 0.0, "l1_infer": 0.0, "done": 0.0, "visible": 0.0, "target": 0.0}
    n_valid, n = 0.0, 0
    with torch.random.fork_rng(devices=devices), torch.no_grad():
        torch.manual_seed(seed)
        for start in range(0, len(data), batch_size):
            idx = np.arange(start, min(start + batch_size, len(data)))
            batch = data.batch(idx, device)
            _, parts = policy(batch)
            valid = float((~data.is_pad[idx]).sum())
            sums["l1"] += parts["l1"] * valid
            sums["l1_infer"] += policy.inference_l1(batch) * valid
            sums["kl"] += parts["kl"] * len(idx)
            sums["done"] += parts.get("done", 0.0) * len(idx)
            sums["visible"] += parts.get("visible", 0.0) * len(idx)
            sums["target"] += parts.get("target", 0.0) * len(idx)
            n_valid += valid
            n += len(idx)
    policy.train(was_training)
    out = {"l1": sums["l1"] / n_valid, "kl": sums["kl"] / n, "l1_infer": sums["l1_infer"] / n_valid}
    out["loss"] = out["l1"] + policy.config.kl_weight * out["kl"]
    if policy.config.done_head:
        out["done"] = sums["done"] / n
        out["loss"] += policy.config.done_weight * out["done"]
    if policy.config.visible_weight > 0:
        out["visible"] = sums["visible"] / n
        out["loss"] += policy.config.visible_weight * out["visible"]
    if policy.config.target_weight > 0:
        out["target"] = sums["target"] / n
        out["loss"] += policy.config.target_weight * out["target"]
    return out


def lr_factor(config: ACTConfig, step: int) -> float:
    """The learning rate at ``step`` (1..steps) as a fraction of ``config.lr`` (and of
    ``lr_backbone``): 1 throughout for ``lr_schedule: constant``; for ``cosine`` half a cosine from
    1 at step 1 to ``lr_final_fraction`` at the last step."""
    if config.lr_schedule == "constant" or config.steps <= 1:
        return 1.0
    progress = (min(max(step, 1), config.steps) - 1) / (config.steps - 1)
    final = config.lr_final_fraction
    return final + (1.0 - final) * 0.5 * (1.0 + math.cos(math.pi * progress))


class WeightAverage:
    """An exponential moving average of a policy's weights (``act.ema_decay``).

    ``update(step)`` after each optimiser step folds the trained weights in with the decay
    ``min(decay, (1 + step) / (10 + step))``, so the first steps do not leave the random
    initialisation in the average. The trained parameters and the running means and variances
    of trained BatchNorm layers are averaged; everything else (frozen parts, the normalisation
    statistics, the batch counters) is copied, so that it stays exactly the trained policy's
    (``trained_parts: done_head`` leaves the motion bit for bit). ``policy`` is the averaged copy, in
    eval mode: validation judges it and the checkpoints hold it.
    """

    def __init__(self, policy: ACTPolicy, decay: float):
        import copy
        self.decay = float(decay)
        self.source = policy
        self.policy = copy.deepcopy(policy).eval()
        for p in self.policy.parameters():
            p.requires_grad_(False)
        self.averaged = {name for name, p in policy.named_parameters() if p.requires_grad} | {
            f"{module}.{stat}" for module, m in policy.named_modules()
            if isinstance(m, torch.nn.modules.batchnorm._BatchNorm) and m.weight is not None and m.weight.requires_grad
            for stat in ("running_mean", "running_var")}

    @torch.no_grad()
    def update(self, step: int) -> None:
        d = min(self.decay, (1.0 + step) / (10.0 + step))
        new = self.source.state_dict()
        for key, value in self.policy.state_dict().items():
            if key in self.averaged:
                value.mul_(d).add_(new[key].detach(), alpha=1.0 - d)
            else:
                value.copy_(new[key])


def plot_losses(path: Path, history: dict, title: str) -> Path:
    """Train (per step, and a moving average) and validation L1 and KL against the step, and the
    done head's cross-entropy where there is one (the one loss that moves with trained_parts:
    done_head)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    panels = [("l1", "L1 (normalised actions)"), ("kl", "KL")]
    if np.isfinite(np.asarray(history.get("done", []), float)).any():
        panels.append(("done", "done head (binary cross-entropy)"))
    fig = Figure(figsize=(5 * len(panels), 4), dpi=100)
    FigureCanvasAgg(fig)  # Agg, without touching pyplot's global backend
    steps = np.asarray(history["step"])
    for ax, (key, name) in zip(np.atleast_1d(fig.subplots(1, len(panels))), panels):
        y = np.asarray(history[key], float)
        ax.plot(steps, y, color="tab:blue", alpha=0.25, lw=0.8)
        win = max(1, len(y) // 50)
        if win > 1:
            smooth = np.convolve(y, np.ones(win) / win, mode="valid")
            ax.plot(steps[win - 1:], smooth, color="tab:blue", lw=1.5, label=f"train (mean of {win})")
        else:
            ax.plot([], [], color="tab:blue", label="train")
        if history["val"]:
            ax.plot([v["step"] for v in history["val"]], [v.get(key, np.nan) for v in history["val"]], "o-",
                    color="tab:orange", ms=4, label="validation")
            if key == "l1":
                ax.plot([v["step"] for v in history["val"]], [v["l1_infer"] for v in history["val"]], "s--",
                        color="tab:green", ms=3, label="validation, z = 0")
        if np.all(y > 0):
            ax.set_yscale("log")
        ax.set_xlabel("step")
        ax.set_title(name)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path)
    return path


# --------------------------------------------------------------------------- training
def train(data_dir: str | Path | list, out_dir: str | Path, config: ACTConfig | None = None, steps: int | None = None,
          seed: int | None = None, device: str | torch.device | None = None, progress: bool = True,
          max_episodes: int | None = None, init: str | Path | None = None, strict: bool = False) -> dict:
    """Train a policy on the successful episodes of ``data_dir``; write ``policy.pt`` (best
    validation loss, or the last step without a validation split), ``loss.png`` and
    ``metrics.json`` into ``out_dir``.

    Args:
        config: hyper-parameters (defaults: ``ACTConfig()``); ``steps`` and ``seed`` override it.
        device: ``cpu``, ``cuda``, ``cuda:N``; ``None``: CUDA when available.
        progress: a tqdm bar on stderr.
        max_episodes: use only the first N episode files (sorted by name), for
            success-vs-number-of-demonstrations curves.
        init: a checkpoint to start from (a DAgger round fine-tunes the policy that collected
            it): its weights and its normalisation statistics are kept, and its training scenes
            are added to this run's, so evaluation still refuses them. Its network shape must
            match ``config``'s.
        strict: refuse to train if any episode file is bad (DatasetError naming every one);
            by default each bad file (unreadable, truncated, damaged, NaN or inf actions or Δp)
            is named on stderr, skipped and listed in metrics.json's ``skipped_files``.
    Returns:
        The metrics written to metrics.json (on a torchrun rank other than 0, which writes
        nothing: ``{"rank": r, "world_size": n}``).
    """
    from tqdm import tqdm

    wall0 = time.perf_counter()
    config = config or ACTConfig()
    overrides = {k: v for k, v in (("steps", steps), ("seed", seed)) if v is not None}
    if overrides:
        config = config.replace(**overrides)
    if config.trained_parts != "all" and init is None:
        raise ConfigError(f"act.trained_parts: {config.trained_parts} trains part of a trained policy: "
                          "give the checkpoint to start from (hvp train --init CHECKPOINT)")
    ranks, dev = join_ranks(device)
    if config.batch_size % ranks.world:
        raise ConfigError(f"batch_size {config.batch_size} does not split evenly over {ranks.world} torchrun ranks")
    lead = ranks.rank == 0  # validates, writes the files, shows the progress bar
    data_dirs = [Path(d) for d in data_dir] if isinstance(data_dir, (list, tuple)) else [Path(data_dir)]
    data_dir, out_dir = ", ".join(str(d) for d in data_dirs), Path(out_dir)

    loaded, skipped = [], []
    for d in data_dirs:
        episodes, bad = load_episodes(d, strict=strict)
        loaded += episodes
        skipped += [str(err) for err in bad]
    for why in skipped if lead else ():  # as hvp dataset convert names the bags it skips
        print(f"skipped: {why}", file=sys.stderr, flush=True)
    check_one_resolution(data_dir, loaded)
    if loaded and lead:
        w, h = int(loaded[0].metadata["image_width"]), int(loaded[0].metadata["image_height"])
        if w * h < config.image_width * config.image_height:
            print(f"warning: the demonstrations are {w}x{h}, smaller than the policy's {config.image_width}x"
                  f"{config.image_height}: training enlarges them, but evaluation renders at the policy's size, so "
                  f"it will see sharper images than it learnt from; record at its size "
                  f"(hvp collect --image-size {config.image_width}x{config.image_height})", file=sys.stderr, flush=True)
    if max_episodes is not None:
        if max_episodes < 1:
            raise DatasetError(f"max_episodes must be >= 1, got {max_episodes}")
        if max_episodes > len(loaded):
            raise DatasetError(f"{data_dir} holds {len(loaded)} episodes, fewer than the {max_episodes} asked for")
        loaded = loaded[:max_episodes]
    episodes = [e for e in loaded if trainable(e)]  # as load_dataset's default
    if not episodes:
        raise DatasetError(f"{data_dir}: none of the {len(loaded)} episodes succeeded; nothing to learn from")
    rng = np.random.default_rng(config.seed)
    train_idx, val_idx = split_episodes(len(episodes), config.val_fraction, rng)
    train_eps = [episodes[i] for i in train_idx]
    val_eps = [episodes[i] for i in val_idx]
    train_set, val_set = ChunkDataset(train_eps, config), ChunkDataset(val_eps, config)
    unlabelled = sorted({str(e.path.parent) for e in episodes if "disturbance" not in e.metadata}) \
        if config.target_weight > 0 else []
    for folder in unlabelled if lead else ():
        print(f"note: {folder} does not say how its plants moved (recorded before episodes carried it): the target "
              f"head does not learn from it; hvp dataset annotate {folder} --disturbance KIND says it",
              file=sys.stderr, flush=True)
    val_set.target_scale = train_set.target_scale  # the validation loss on the training set's scale
    stats = compute_stats(np.concatenate([e.delta_pose for e in train_eps]),
                          np.concatenate([e.action for e in train_eps]))
    start = None
    if init is not None:
        from .policy import load_checkpoint
        start = load_checkpoint(init)
        stats = start.get_stats()  # the weights were fitted to these
    if lead:
        out_dir.mkdir(parents=True, exist_ok=True)
    ckpt_path = out_dir / CHECKPOINT_NAME
    # Scene seeds travel in the checkpoint, so that evaluation can refuse scenes it has seen.
    split_info = {"data_dir": str(data_dir),
                  "train_episodes": [f"{e.path.parent.name}/{e.path.name}" for e in train_eps],
                  "val_episodes": [f"{e.path.parent.name}/{e.path.name}" for e in val_eps],
                  "train_seeds": sorted({int(e.metadata["seed"]) for e in train_eps if "seed" in e.metadata}),
                  "val_seeds": sorted({int(e.metadata["seed"]) for e in val_eps if "seed" in e.metadata})}
    if start is not None:
        seen = set(start.extra.get("train_seeds", [])) | set(start.extra.get("val_seeds", []))
        split_info["train_seeds"] = sorted(set(split_info["train_seeds"]) | seen)
        split_info["init"] = {"checkpoint": str(init), "data_dir": start.extra.get("data_dir"),
                              "step": start.extra.get("step")}
    counts = {"loaded": len(loaded), "successful": len(episodes), "train": len(train_eps), "val": len(val_eps)}
    del loaded, episodes, train_eps, val_eps  # the samples hold their own copy of the images

    history: dict = {"step": [], "loss": [], "l1": [], "kl": [], "done": [], "visible": [], "target": [], "lr": [], "val": []}
    best = {"loss": float("inf"), "step": None}
    with _deterministic():
        torch.manual_seed(config.seed)
        policy = ACTPolicy(config, stats).to(dev)
        if start is not None:
            state = start.model.state_dict()
            if config.trained_parts == "done_head":
                # A done head of another input (done_head_input) starts afresh, every layer of it;
                # the rest must fit.
                own = policy.model.state_dict()
                head = [k for k in set(own) | set(state) if k.startswith("done_head.")]
                if any(k not in own or k not in state or own[k].shape != state[k].shape for k in head):
                    state = {**{k: v for k, v in state.items() if not k.startswith("done_head.")},
                             **{k: own[k] for k in head if k in own}}
            try:
                policy.model.load_state_dict(state, strict=True)
            except RuntimeError as err:
                raise ConfigError(f"--init {init}: its network does not fit this config: "
                                  f"{str(err).splitlines()[0]}") from err
        # Frozen before DDP wraps the policy: DDP waits for a gradient of every parameter that
        # requires one when it is built (a frozen one after that would hang its reduction).
        trained = {id(p) for p in policy.trainable_parameters()}
        for p in policy.parameters():
            p.requires_grad_(id(p) in trained)  # frozen: no gradient, and AdamW never sees it
        model = policy
        if ranks.world > 1:  # gradients averaged over the ranks during backward
            from torch.nn.parallel import DistributedDataParallel
            if dev.type == "cuda":  # batch statistics over the whole batch, as one process computes them
                policy = torch.nn.SyncBatchNorm.convert_sync_batchnorm(policy)
            model = DistributedDataParallel(policy, device_ids=[dev.index] if dev.type == "cuda" else None)
        optimizer = torch.optim.AdamW(
            [{"params": [p for p in policy.model.other_parameters if id(p) in trained], "lr": config.lr},
             {"params": [p for p in policy.model.backbone_parameters if id(p) in trained], "lr": config.lr_backbone}],
            weight_decay=config.weight_decay)
        sampler = _BatchSampler(len(train_set), config.batch_size, rng)
        average = WeightAverage(policy, config.ema_decay) if config.ema_decay > 0 and lead else None
        kept = average.policy if average is not None else policy  # what validation judges and checkpoints hold
        augmenting = (config.augment_shift_px or config.augment_colour or config.augment_depth_noise_m
                      or config.delta_pose_dropout or config.delta_pose_noise)
        aug_rng = np.random.default_rng([config.seed, 2]) if augmenting else None  # its own stream
        bar = tqdm(range(1, config.steps + 1), desc="train", unit="step", file=sys.stderr,
                   disable=not (progress and lead), dynamic_ncols=True)
        train_wall0 = time.perf_counter()
        policy.train()
        base_lrs = [group["lr"] for group in optimizer.param_groups]
        for step in bar:
            factor = lr_factor(config, step)
            for group, base in zip(optimizer.param_groups, base_lrs):
                group["lr"] = base * factor
            history["lr"].append(config.lr * factor)
            batch = train_set.batch(sampler.next(), "cpu" if ranks.world > 1 else dev, augment=aug_rng,
                                    dp_std=stats["delta_pose_std"])
            if ranks.world > 1:  # every rank drew the whole batch (the same streams): its slice
                part = ranks.shard(len(batch["done"]))
                batch = {k: v[part].to(dev) for k, v in batch.items()}
            loss, parts = model(batch)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            if config.grad_clip_norm > 0:
                torch.nn.utils.clip_grad_norm_(policy.parameters(), config.grad_clip_norm)
            optimizer.step()
            if average is not None:
                average.update(step)
            parts = _mean_over_ranks(parts, ranks, dev)
            history["step"].append(step)
            for key in ("loss", "l1", "kl"):
                history[key].append(parts[key])
            history["done"].append(parts.get("done", float("nan")))
            history["visible"].append(parts.get("visible", float("nan")))
            history["target"].append(parts.get("target", float("nan")))
            if lead and len(val_set) and (step % config.val_every == 0 or step == config.steps):
                val = evaluate(kept, val_set, config.batch_size, config.seed + 1, dev)
                history["val"].append({"step": step, **val})
                if val["loss"] < best["loss"]:
                    best = {"loss": val["loss"], "step": step}
                    save_checkpoint(ckpt_path, kept, {"step": step, "val": val, "seed": config.seed, **split_info})
                bar.set_postfix(l1=f"{parts['l1']:.3f}", kl=f"{parts['kl']:.3f}", val=f"{val['loss']:.3f}",
                                refresh=False)
            elif step % 10 == 0 or step == 1:
                postfix = {"l1": f"{parts['l1']:.3f}", "kl": f"{parts['kl']:.3f}"}
                if best["step"] is not None:
                    postfix["best_val"] = f"{best['loss']:.3f}"
                bar.set_postfix(postfix, refresh=False)
        bar.close()
        train_wall = time.perf_counter() - train_wall0
        if not lead:
            return _leave_ranks(ranks, {"rank": ranks.rank, "world_size": ranks.world})
        if not len(val_set):
            save_checkpoint(ckpt_path, kept, {"step": config.steps, "seed": config.seed, **split_info})
        else:  # the last step too: checkpoint selection by rollouts on val scenes may prefer it
            save_checkpoint(out_dir / LAST_CHECKPOINT_NAME, kept, {"step": config.steps, "seed": config.seed,
                                                                    **split_info})
        if average is not None:
            save_checkpoint(out_dir / LAST_TRAINED_NAME, policy, {"step": config.steps, "seed": config.seed,
                                                                  "weights": "the last step's, not their average",
                                                                  **split_info})

    fit = demo_fit(kept, val_set, train_set) if len(val_set) else None  # what the stream is worth, offline
    tail = max(1, min(50, len(history["l1"]) // 10 or 1))
    final_train = {key: float(np.mean(history[key][-tail:])) for key in ("loss", "l1", "kl", "done", "visible", "target")}
    title = (f"ACT: {counts['train']} train / {counts['val']} val episodes, {config.steps} steps"
             + (f", best val {best['loss']:.4f} at step {best['step']}" if best["step"] is not None else ""))
    plot_path = plot_losses(out_dir / LOSS_PLOT_NAME, history, title)
    every = max(1, config.steps // 200)
    train_curve = [{"step": history["step"][min(i + every, len(history["step"])) - 1],
                    **{k: float(np.mean(history[k][i:i + every])) for k in ("loss", "l1", "kl", "lr")}}
                   for i in range(0, len(history["step"]), every)]
    metrics = {
        "steps": config.steps,
        "seed": config.seed,
        "device": str(dev),
        "wall_time_s": round(time.perf_counter() - wall0, 3),
        "train_time_s": round(train_wall, 3),
        "steps_per_s": round(config.steps / max(train_wall, 1e-9), 3),
        "best_val_loss": None if best["step"] is None else best["loss"],
        "best_step": best["step"],
        "final_train": final_train,
        "final_val": history["val"][-1] if history["val"] else None,
        "demo_fit": fit,  # act/probe.py: held-out L1 with the live frame, the first frame, Δp zero; Δp-linear
        "episodes": counts,
        "samples": {"train": len(train_set), "val": len(val_set)},
        # the target head's labels (episodes/targets.py) were divided by these; how many it knew
        **({"target_scale": [float(v) for v in train_set.target_scale],
            "target_known": int(np.isfinite(train_set.target).all(axis=1).sum()),
            "target_unlabelled_folders": unlabelled} if config.target_weight > 0 else {}),
        "batch_size": sampler.batch_size,
        "world_size": ranks.world, "distributed_backend": ranks.backend,
        "parameters": policy.n_parameters,
        "checkpoint": str(ckpt_path),
        "checkpoint_mb": round(ckpt_path.stat().st_size / 1e6, 3),
        "loss_plot": str(plot_path),
        **split_info,
        "skipped_files": skipped,
        "config": config.to_dict(),
        "history": {"train": train_curve, "val": history["val"]},
    }
    (out_dir / METRICS_NAME).write_text(json.dumps(metrics, indent=2) + "\n")
    return _leave_ranks(ranks, metrics)


def _leave_ranks(ranks: Ranks, result: dict) -> dict:
    """Wait for every rank (rank 0 has written the files), then leave the process group."""
    if ranks.world > 1:
        import torch.distributed as dist
        dist.barrier()
        dist.destroy_process_group()
    return result


# --------------------------------------------------------------------------- hvp probe
def _resolve(names: list[str], folders: list[Path]) -> list[Path]:
    """Episode names as a checkpoint records them (``folder_name/file``) -> paths under ``folders``."""
    by_name = {f.name: f for f in folders}
    out, missing = [], []
    for name in names:
        folder, _, file = str(name).rpartition("/")
        path = by_name[folder] / file if folder in by_name else None
        (out if path is not None and path.is_file() else missing).append(path or name)
    if missing:
        raise HvpError(f"{len(missing)} of the checkpoint's episodes are not found under "
                       f"{', '.join(str(f) for f in folders)} (first: {missing[0]}): give their folders with --data")
    return out


def probe_checkpoint(checkpoint: str | Path, data: list[str] | None = None, fit_episodes: int = 300,
                     seed: int = 0) -> dict:
    """:func:`probe.demo_fit` for a trained checkpoint on the held-out episodes it records (its run's
    validation split), the Δp fit on ``fit_episodes`` of its training episodes (seeded). ``data``:
    the folders that hold them (default: those it was trained on)."""
    from ..episodes.dataset import load_episode
    from .policy import load_checkpoint
    policy = load_checkpoint(checkpoint)
    extra = policy.extra
    if not extra.get("val_episodes"):
        raise HvpError(f"{checkpoint}: the checkpoint records no held-out episodes (trained without a validation "
                       "split, or before checkpoints named them)")
    folders = [Path(d.strip()) for d in (data or str(extra.get("data_dir", "")).split(","))]
    val_paths = _resolve(extra["val_episodes"], folders)
    names = list(extra.get("train_episodes", []))
    rng = np.random.default_rng(seed)
    picked = sorted(rng.choice(len(names), min(fit_episodes, len(names)), replace=False)) if names else []
    fit_paths = _resolve([names[i] for i in picked], folders)
    val_set = ChunkDataset([load_episode(p) for p in val_paths], policy.config)
    fit_set = ChunkDataset([load_episode(p) for p in fit_paths], policy.config)
    fit = demo_fit(policy, val_set, fit_set)
    return {"checkpoint": str(checkpoint), "val_episodes": len(val_paths), "fit_episodes": len(fit_paths),
            "demo_fit": fit}


# --------------------------------------------------------------------------- hvp train
def run_train_command(args: argparse.Namespace) -> int:
    """``hvp train`` (its options: ``hvp``'s parser, cli.py): progress on stderr; with ``--json``
    the metrics (less the loss history, which is in metrics.json) as one JSON object on stdout."""
    config = load_config(ACTConfig, args.config)
    metrics = train(args.data, args.out, config, steps=args.steps, seed=args.seed, device=args.device, progress=True,
                    max_episodes=args.max_episodes, init=args.init, strict=args.strict)
    if "rank" in metrics:  # a torchrun rank other than 0: rank 0 reports
        return 0
    if args.json:
        print_json({k: v for k, v in metrics.items() if k != "history"})
    else:
        best = metrics["best_val_loss"]
        info(f"trained {metrics['steps']} steps on {metrics['episodes']['train']} episodes "
             f"({metrics['samples']['train']} samples) in {metrics['wall_time_s']:.1f} s on {metrics['device']}"
             + (f" x {metrics['world_size']} ranks ({metrics['distributed_backend']})" if metrics["world_size"] > 1 else "")
             + f"; final train L1 {metrics['final_train']['l1']:.4f}, KL {metrics['final_train']['kl']:.4f}"
             + (f"; best val loss {best:.4f} at step {metrics['best_step']}" if best is not None else ""))
        if metrics["demo_fit"] is not None:
            info(describe(metrics["demo_fit"]))
        info(f"wrote {metrics['checkpoint']} ({metrics['checkpoint_mb']:.1f} MB), {metrics['loss_plot']}, "
             f"{Path(args.out) / METRICS_NAME}")
    return 0
