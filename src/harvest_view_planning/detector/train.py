"""Training of the fruit detector (``hvp detect train``).

Images are split *by scene* into train and validation (``val_fraction``, seeded). AdamW with a
linear warm-up and a cosine decay; augmentation by horizontal flips and brightness/colour
gain. ``out/detector.pt`` is the final model, ``out/metrics.json`` records the run (the command,
loss history, validation AP and how well the score tracks the target's visible fraction) and
``out/loss.png`` plots the losses. For a given seed a CPU run is deterministic.
"""
from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from ..errors import ConfigError
from .boxes import iou_matrix
from .data import DetectorData
from .model import DetectorConfig, FruitNet, decode, detection_loss, encode_targets, images_to_tensor, save_detector

MODEL_NAME = "detector.pt"
METRICS_NAME = "metrics.json"
LOSS_PLOT_NAME = "loss.png"
#: Validation AP counts fruits at least this visible (the score is trained to be the visible fraction).
AP_MIN_QUALITY = 0.5


@dataclass
class TrainConfig:
    steps: int = 1200
    batch_size: int = 32
    lr: float = 3e-3
    weight_decay: float = 1e-4
    warmup_steps: int = 50
    val_fraction: float = 0.1
    val_every: int = 300
    seed: int = 0
    flip: bool = True
    colour_jitter: float = 0.15  # brightness gain in 1 +- this, per-channel gain in 1 +- this / 3

    def __post_init__(self):
        if self.steps < 1 or self.batch_size < 1:
            raise ConfigError(f"steps and batch_size must be >= 1, got {self.steps}, {self.batch_size}")
        if not 0.0 <= self.val_fraction < 1.0:
            raise ConfigError(f"val_fraction must be in [0, 1), got {self.val_fraction}")
        if self.lr <= 0:
            raise ConfigError(f"lr must be > 0, got {self.lr}")


def split_by_scene(data: DetectorData, val_fraction: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Image indices (train, val); no scene has images on both sides."""
    scenes = np.unique(data.scene_seed)
    rng = np.random.default_rng([seed, 11])
    n_val = int(round(len(scenes) * val_fraction)) if len(scenes) > 1 else 0
    val_scenes = set(rng.permutation(scenes)[:n_val].tolist())
    is_val = np.array([s in val_scenes for s in data.scene_seed])
    return np.nonzero(~is_val)[0], np.nonzero(is_val)[0]


def _targets(data: DetectorData, config: DetectorConfig, flip: bool):
    heats, regs, masks = [], [], []
    for n in range(len(data)):
        boxes, q = data.labels(n)
        if flip:
            boxes = boxes.copy()
            boxes[:, [0, 2]] = config.width - boxes[:, [2, 0]]
        h, r, m = encode_targets(boxes, q, config)
        heats.append(h)
        regs.append(r)
        masks.append(m)
    return torch.from_numpy(np.stack(heats)), torch.from_numpy(np.stack(regs)), torch.from_numpy(np.stack(masks))


def _lr_at(step: int, cfg: TrainConfig) -> float:
    if step < cfg.warmup_steps:
        return cfg.lr * (step + 1) / cfg.warmup_steps
    t = (step - cfg.warmup_steps) / max(1, cfg.steps - cfg.warmup_steps)
    return cfg.lr * 0.5 * (1 + math.cos(math.pi * min(1.0, t)))


def average_precision(pred: list[tuple[np.ndarray, np.ndarray]], gt: list[tuple[np.ndarray, np.ndarray]],
                      iou_threshold: float = 0.5, min_quality: float = AP_MIN_QUALITY) -> dict:
    """AP (all-point interpolation) of fruits with quality >= ``min_quality``; detections that
    match a less visible fruit are ignored (neither right nor wrong)."""
    records, n_gt = [], 0
    for (boxes, scores), (gboxes, gq) in zip(pred, gt):
        counted = gq >= min_quality
        n_gt += int(counted.sum())
        taken = np.zeros(len(gboxes), bool)
        ious = iou_matrix(boxes, gboxes) if len(gboxes) else np.zeros((len(boxes), 0))
        for i in np.argsort(-scores, kind="stable"):
            j = int(np.argmax(ious[i])) if ious.shape[1] else -1
            if j >= 0 and ious[i, j] >= iou_threshold and not taken[j]:
                taken[j] = True
                if counted[j]:
                    records.append((scores[i], 1))
                continue  # a less visible fruit: ignored
            records.append((scores[i], 0))
    if n_gt == 0:
        return {"ap": float("nan"), "recall": float("nan"), "fruits": 0}
    records.sort(key=lambda r: -r[0])
    tp = np.cumsum([r[1] for r in records]) if records else np.zeros(0)
    fp = np.cumsum([1 - r[1] for r in records]) if records else np.zeros(0)
    recall = tp / n_gt
    precision = tp / np.maximum(tp + fp, 1)
    mrec = np.concatenate([[0.0], recall, [1.0]])
    mpre = np.concatenate([[1.0], precision, [0.0]])
    mpre = np.maximum.accumulate(mpre[::-1])[::-1]
    ap = float(np.sum((mrec[1:] - mrec[:-1]) * mpre[1:]))
    return {"ap": ap, "recall": float(recall[-1]) if len(recall) else 0.0, "fruits": n_gt}


def validate(model: FruitNet, data: DetectorData, batch_size: int = 64) -> dict:
    """Validation loss, AP50 on well-visible fruits, and the target score vs its visible fraction."""
    from .boxes import Detection, target_confidence
    if len(data) == 0:
        return {}
    cfg = model.config
    heat_t, reg_t, mask = _targets(data, cfg, flip=False)
    was = model.training
    model.eval()
    preds, sums, n = [], {"loss": 0.0, "heat": 0.0, "reg": 0.0}, 0
    with torch.no_grad():
        for a in range(0, len(data), batch_size):
            sl = slice(a, min(a + batch_size, len(data)))
            heat, reg = model(images_to_tensor(data.images[sl]))
            _, parts = detection_loss(heat, reg, heat_t[sl], reg_t[sl], mask[sl])
            k = sl.stop - sl.start
            for key in sums:
                sums[key] += parts[key] * k
            n += k
            preds.extend(decode(heat, reg, cfg, min_score=0.05))
    model.train(was)
    gt = [data.labels(i) for i in range(len(data))]
    ap = average_precision(preds, gt)
    # The target's score (0 when missed) against its visible fraction, where it is labelled.
    scores, quality = [], []
    for i, (boxes, sc) in enumerate(preds):
        gboxes, gq = gt[i]
        tmask = data.is_target[data.offsets[i]:data.offsets[i + 1]]
        if not tmask.any():
            continue
        dets = [Detection("fruit", float(s), b) for b, s in zip(boxes, sc)]
        scores.append(target_confidence(dets, gboxes[tmask][0], gboxes[~tmask]))
        quality.append(float(gq[tmask][0]))
    scores, quality = np.array(scores), np.array(quality)
    corr = float(np.corrcoef(scores, quality)[0, 1]) if len(scores) > 2 and scores.std() > 0 else float("nan")
    return {**{k: v / n for k, v in sums.items()}, "ap50": ap["ap"], "recall50": ap["recall"], "ap_fruits": ap["fruits"],
            "target_score_mae": float(np.mean(np.abs(scores - quality))) if len(scores) else float("nan"),
            "target_score_corr": corr, "targets": int(len(scores))}


def train_detector(data: DetectorData, out_dir: str | Path, config: TrainConfig | None = None,
                   model_config: DetectorConfig | None = None, progress: bool = True, command: str = "") -> dict:
    """Train on ``data``; writes detector.pt, metrics.json and loss.png into ``out_dir``.

    Returns:
        The metrics written to metrics.json.
    """
    from tqdm import tqdm
    cfg = config or TrainConfig()
    mcfg = model_config or DetectorConfig(width=int(data.images.shape[2]), height=int(data.images.shape[1]))
    if (data.images.shape[2], data.images.shape[1]) != (mcfg.width, mcfg.height):
        raise ConfigError(f"data images are {data.images.shape[2]}x{data.images.shape[1]}, the network takes "
                          f"{mcfg.width}x{mcfg.height}")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    prev_det = torch.are_deterministic_algorithms_enabled()
    torch.use_deterministic_algorithms(True, warn_only=True)
    try:
        torch.manual_seed(cfg.seed)
        rng = np.random.default_rng([cfg.seed, 3])
        train_idx, val_idx = split_by_scene(data, cfg.val_fraction, cfg.seed)
        train, val = data.subset(train_idx), data.subset(val_idx)
        targets = [_targets(train, mcfg, flip=False)] + ([_targets(train, mcfg, flip=True)] if cfg.flip else [])
        model = FruitNet(mcfg)
        decay = [p for n, p in model.named_parameters() if p.ndim > 1]
        no_decay = [p for n, p in model.named_parameters() if p.ndim <= 1]
        opt = torch.optim.AdamW([{"params": decay, "weight_decay": cfg.weight_decay},
                                 {"params": no_decay, "weight_decay": 0.0}], lr=cfg.lr)
        history, val_history = [], []
        order = np.zeros(0, int)
        bs = min(cfg.batch_size, len(train))
        bar = tqdm(range(cfg.steps), desc="train detector", unit="step", file=sys.stderr, disable=not progress)
        t_train = time.perf_counter()
        for step in bar:
            if len(order) < bs:
                order = np.concatenate([order, rng.permutation(len(train))])
            idx, order = order[:bs], order[bs:]
            flips = rng.random(bs) < 0.5 if cfg.flip else np.zeros(bs, bool)
            imgs = train.images[idx].copy()
            imgs[flips] = imgs[flips][:, :, ::-1]
            x = images_to_tensor(imgs)  # (B, 3, H, W)
            if cfg.colour_jitter > 0:
                j = cfg.colour_jitter
                gain = rng.uniform(1 - j, 1 + j, (bs, 1, 1, 1)) * rng.uniform(1 - j / 3, 1 + j / 3, (bs, 3, 1, 1))
                x = ((x + 0.5) * torch.from_numpy(gain).float()).clamp(0, 1) - 0.5
            src = [targets[int(f)] for f in flips]
            heat_t = torch.stack([s[0][i] for s, i in zip(src, idx)])
            reg_t = torch.stack([s[1][i] for s, i in zip(src, idx)])
            mask = torch.stack([s[2][i] for s, i in zip(src, idx)])
            for group in opt.param_groups:
                group["lr"] = _lr_at(step, cfg)
            heat, reg = model(x)
            loss, parts = detection_loss(heat, reg, heat_t, reg_t, mask)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            history.append({"step": step + 1, **parts})
            bar.set_postfix(loss=f"{parts['loss']:.3f}")
            if len(val) and ((step + 1) % cfg.val_every == 0 or step + 1 == cfg.steps):
                val_history.append({"step": step + 1, **validate(model, val)})
        train_time = time.perf_counter() - t_train
    finally:
        torch.use_deterministic_algorithms(prev_det)
    final_val = val_history[-1] if val_history else {}
    extra = {"train_seeds": sorted(set(int(s) for s in train.scene_seed)), "command": command,
             "val": final_val, "config": asdict(cfg)}
    path = save_detector(out_dir / MODEL_NAME, model, extra)
    tail = history[-50:]
    metrics = {
        "command": command, "steps": cfg.steps, "seed": cfg.seed, "device": "cpu", "threads": torch.get_num_threads(),
        "wall_time_s": round(time.perf_counter() - t0, 1), "train_time_s": round(train_time, 1),
        "images": {"train": len(train), "val": len(val)},
        "scenes": {"train": int(len(np.unique(train.scene_seed))), "val": int(len(np.unique(val.scene_seed)))},
        "parameters": int(sum(p.numel() for p in model.parameters())),
        "model": str(path), "model_mb": round(path.stat().st_size / 1e6, 3),
        "final_train": {k: float(np.mean([h[k] for h in tail])) for k in ("loss", "heat", "reg")},
        "final_val": final_val, "val_history": val_history,
        "config": asdict(cfg), "model_config": {**asdict(mcfg), "channels": list(mcfg.channels)},
        "history": history,
    }
    metrics["loss_plot"] = str(_plot(history, val_history, out_dir / LOSS_PLOT_NAME))
    (out_dir / METRICS_NAME).write_text(json.dumps(metrics, indent=1) + "\n")
    return metrics


def _plot(history: list[dict], val_history: list[dict], path: Path) -> Path:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7, 4))
    steps = [h["step"] for h in history]
    k = max(1, len(history) // 100)
    smooth = lambda v: np.convolve(v, np.ones(k) / k, mode="valid")  # noqa: E731
    for key in ("loss", "heat", "reg"):
        ax.plot(steps[k - 1:], smooth([h[key] for h in history]), label=f"train {key}")
    if val_history:
        ax.plot([v["step"] for v in val_history], [v["loss"] for v in val_history], "ko-", label="validation loss")
    ax.set_yscale("log")
    ax.set_xlabel("step")
    ax.set_ylabel("loss (per fruit)")
    ax.set_title("fruit detector training")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
