"""The ACT policy: preprocessing, normalisation, loss, checkpoints, and the episode planner.

* :func:`preprocess_rgbd` turns an observation (RGB uint8 + depth in metres with NaN) into the
  network's (4, H, W) input: RGB / 255, depth with no return -> 0, clipped to
  [0, max_depth_m] / max_depth_m; other sizes of the same aspect ratio are resized with cv2
  (area for colour, nearest for depth, as :mod:`~harvest_view_planning.episodes.dataset` does).
* :class:`ACTPolicy` holds the config, the network and the Δp/action statistics (mean/std, stored
  in the checkpoint): ``forward(batch) -> (loss, parts)``, ``predict_action_chunk``,
  ``select_action`` (with the temporal ensemble) and ``reset``.
* :func:`save_checkpoint` / :func:`load_checkpoint`: plain dicts and tensors, read back with
  ``torch.load(..., weights_only=True)``; anything else raises :class:`CheckpointError`.
* :class:`ActPlanner`: the :class:`~harvest_view_planning.episodes.episode.Planner` (``name = "act"``). It
  sees only the observation, never the simulator.
"""
from __future__ import annotations

import contextlib
import json
import os
from pathlib import Path

import numpy as np
import torch
from torch import Tensor, nn

from ..world.config import from_dict
from ..errors import ConfigError, HvpError
from ..common.jsonio import plain
from .config import ACTION_DIM, STATE_DIM, ACTConfig
from .ensembler import TemporalEnsembler
from .model import ACT

#: Version of the checkpoint layout; a file of another version is refused.
FORMAT_VERSION = 1
CHECKPOINT_KIND = "harvest_view_planning.act"
STAT_KEYS = ("delta_pose_mean", "delta_pose_std", "action_mean", "action_std")
#: Floor of a standard deviation, so that a constant dimension does not divide by zero.
MIN_STD = 1e-4


class CheckpointError(HvpError, ValueError):
    """A policy checkpoint cannot be used; the message names the file and why."""


class ObservationError(HvpError, ValueError):
    """An observation does not fit the policy (size, aspect ratio, shape); the message says how."""


# --------------------------------------------------------------------------- preprocessing
def _target_size(height: int, width: int, config: ACTConfig) -> None:
    """Raise unless an image of ``width`` x ``height`` can be resized to the policy's size."""
    cw, ch = config.image_width, config.image_height
    if (height, width) != (ch, cw) and height * cw != width * ch:
        raise ObservationError(
            f"image is {width}x{height} (aspect {width / max(height, 1):.4f}) but the policy expects {cw}x{ch} "
            f"(aspect {cw / ch:.4f}); resizing would distort it -- render or crop to the policy's aspect ratio")


def resize_rgbd(rgb: np.ndarray, depth: np.ndarray, config: ACTConfig) -> tuple[np.ndarray, np.ndarray]:
    """(H, W, 3) + (H, W) at any size of the policy's aspect ratio -> the policy's size."""
    from ..common.images import resize_rgbd as resize
    h, w = depth.shape[-2:]
    _target_size(h, w, config)
    return resize(rgb, depth, config.image_width, config.image_height)


def preprocess_rgbd(rgb: np.ndarray, depth: np.ndarray, config: ACTConfig) -> np.ndarray:
    """One observation -> (4, H, W) float32 network input in [0, 1].

    Args:
        rgb: (H, W, 3) uint8.
        depth: (H, W) metres; NaN, inf or <= 0 = no return.
    """
    rgb = np.asarray(rgb)
    depth = np.asarray(depth, dtype=np.float32)
    if rgb.ndim != 3 or rgb.shape[2] != 3 or depth.shape != rgb.shape[:2]:
        raise ObservationError(f"expected rgb (H, W, 3) and depth (H, W) of the same size, got {rgb.shape} and {depth.shape}")
    depth = np.nan_to_num(depth, nan=0.0, posinf=0.0, neginf=0.0)
    rgb, depth = resize_rgbd(rgb, depth, config)
    out = np.empty((4,) + depth.shape, np.float32)  # (4, H, W)
    out[:3] = np.moveaxis(rgb, -1, 0)
    out[:3] *= 1.0 / 255.0
    np.clip(depth, 0.0, config.max_depth_m, out=out[3])
    out[3] *= 1.0 / config.max_depth_m
    return out


def images_to_input(images: np.ndarray, config: ACTConfig) -> np.ndarray:
    """Dataset images (N, H, W, 4) uint16 (RGB 0..255, depth mm, 0 = none) at the policy size
    -> (N, 4, H, W) float32, the same values :func:`preprocess_rgbd` gives."""
    # C order: a channels-last view would make torch pick other (and, for conv, slower) kernels
    x = np.moveaxis(np.asarray(images), -1, 1).astype(np.float32, order="C")  # (N, 4, H, W)
    x[:, :3] *= 1.0 / 255.0
    np.clip(x[:, 3] * 1e-3, 0.0, config.max_depth_m, out=x[:, 3])
    x[:, 3] *= 1.0 / config.max_depth_m
    return x


def _check_delta_pose(delta_pose) -> np.ndarray:
    dp = np.asarray(delta_pose, dtype=np.float32).reshape(-1)
    if dp.shape != (STATE_DIM,) or not np.all(np.isfinite(dp)):
        raise ObservationError(f"delta_pose must be {STATE_DIM} finite values, got {np.asarray(delta_pose)!r}")
    return dp


# --------------------------------------------------------------------------- loss
def act_loss(pred: Tensor, target: Tensor, is_pad: Tensor, mu: Tensor, logvar: Tensor,
             kl_weight: float, done_logit: Tensor | None = None, done_target: Tensor | None = None,
             done_weight: float = 0.0, visible_logit: Tensor | None = None,
             visible_target: Tensor | None = None, visible_weight: float = 0.0, where: Tensor | None = None,
             where_target: Tensor | None = None, target_weight: float = 0.0) -> tuple[Tensor, dict[str, float]]:
    """L1 over the real (unpadded) chunk entries + ``kl_weight`` * KL(q(z) || N(0, I)).

    Args:
        pred, target: (B, k, D) normalised actions.
        is_pad: (B, k) True past the episode end; those entries do not count.
        mu, logvar: (B, L) posterior of z.
    Returns:
        loss (scalar tensor) and {"l1", "kl", "loss"} as floats (and "done", the done head's
        binary cross-entropy, when ``done_logit`` is given; "visible", the visible-fraction head's
        soft cross-entropy over the samples whose fraction is known, when ``visible_logit`` is
        given: the target is the fraction itself, in [0, 1]; "target", the target head's Huber
        loss over the samples whose target position is known, when ``where`` (B, 3) is given,
        against ``where_target`` (B, 3), NaN rows unknown). L1 is the mean over real entries;
        KL is summed over z's dimensions and averaged over the batch.
    """
    valid = (~is_pad.bool()).to(pred.dtype)[..., None]  # (B, k, 1)
    n = (valid.sum() * pred.shape[-1]).clamp_min(1.0)
    l1 = (torch.abs(pred - target) * valid).sum() / n
    kl = (-0.5 * (1.0 + logvar - mu.pow(2) - logvar.exp())).sum(dim=1).mean()
    loss = l1 + kl_weight * kl
    parts = {"l1": float(l1.detach()), "kl": float(kl.detach())}
    if done_logit is not None and done_target is not None:
        bce = nn.functional.binary_cross_entropy_with_logits(done_logit, done_target.to(done_logit.dtype))
        loss = loss + done_weight * bce
        parts["done"] = float(bce.detach())
    if visible_logit is not None and visible_target is not None:
        target = visible_target.to(visible_logit.dtype)
        known = torch.isfinite(target)  # episodes recorded without the ground truth: NaN
        soft = nn.functional.binary_cross_entropy_with_logits(visible_logit[known], target[known], reduction="sum")
        soft = soft / known.sum().clamp_min(1)
        loss = loss + visible_weight * soft
        parts["visible"] = float(soft.detach())
    if where is not None and where_target is not None:
        label = where_target.to(where.dtype)
        known = torch.isfinite(label).all(dim=1)  # (B,) episodes whose scene is not known: NaN
        huber = nn.functional.smooth_l1_loss(where[known], label[known], reduction="sum")
        huber = huber / (known.sum() * label.shape[1]).clamp_min(1)
        loss = loss + target_weight * huber
        parts["target"] = float(huber.detach())
    parts["loss"] = float(loss.detach())
    return loss, parts


def compute_stats(delta_pose: np.ndarray, action: np.ndarray) -> dict[str, np.ndarray]:
    """Mean and std (floored at MIN_STD) of (N, 6) pose changes and (N, 6) actions."""
    dp = np.asarray(delta_pose, np.float64).reshape(-1, STATE_DIM)
    act = np.asarray(action, np.float64).reshape(-1, ACTION_DIM)
    return {"delta_pose_mean": dp.mean(0).astype(np.float32),
            "delta_pose_std": np.maximum(dp.std(0), MIN_STD).astype(np.float32),
            "action_mean": act.mean(0).astype(np.float32),
            "action_std": np.maximum(act.std(0), MIN_STD).astype(np.float32)}


# --------------------------------------------------------------------------- policy
class ACTPolicy(nn.Module):
    """Network + normalisation + temporal ensemble. Tensors in and out of ``forward`` and
    ``predict_action_chunk`` are in physical units (Δp in m and rad, actions in m/s and rad/s);
    images are the (B, 4, H, W) output of :func:`preprocess_rgbd` (with ``previous_frame``,
    (B, 8, H, W): this frame's four channels, then the frame before's)."""

    def __init__(self, config: ACTConfig, stats: dict | None = None):
        super().__init__()
        self.config = config
        self.model = ACT(config)
        for key in STAT_KEYS:
            self.register_buffer(key, torch.ones(6) if key.endswith("std") else torch.zeros(6))
        if stats is not None:
            self.set_stats(stats)
        self.ensembler = TemporalEnsembler(config.chunk_size, config.ensemble_decay, config.temporal_ensemble)
        self.extra: dict = {}  # what the checkpoint carried besides the weights
        self.last_done_probability: float | None = None  # P(ideal view) of the last select_action
        self._previous_frame: np.ndarray | None = None  # (4, H, W): select_action's last frame this episode

    def train(self, mode: bool = True) -> "ACTPolicy":
        """nn.Module's mode switch; with ``trained_parts: done_head`` everything but the done
        head stays in eval mode (no dropout, and batch norm neither uses nor updates batch
        statistics), so training the stop rule leaves the motion exactly as it was."""
        super().train(mode)
        if mode and self.config.trained_parts == "done_head":
            self.model.eval()
            self.model.done_head.train()
        return self

    def trainable_parameters(self) -> list[nn.Parameter]:
        """The weights training changes: all of them, or the done head's alone."""
        if self.config.trained_parts == "done_head":
            return list(self.model.done_head.parameters())
        return list(self.parameters())

    def replace_config(self, **changes) -> None:
        """Change settings that leave the network's shape as it is (the stop rule, say): the
        policy and its network then read the same validated config."""
        self.config = self.config.replace(**changes)
        self.model.config = self.config

    # ------------------------------------------------------------------ statistics
    def set_stats(self, stats: dict) -> None:
        for key in STAT_KEYS:
            if key not in stats:
                raise ValueError(f"normalisation stats lack {key!r}")
            v = torch.as_tensor(np.asarray(stats[key], np.float32))
            if v.shape != (6,) or not torch.isfinite(v).all() or (key.endswith("std") and (v <= 0).any()):
                raise ValueError(f"normalisation stat {key} must be 6 finite values (std > 0), got {v.tolist()}")
            getattr(self, key).copy_(v)

    def get_stats(self) -> dict[str, np.ndarray]:
        return {key: getattr(self, key).detach().cpu().numpy().copy() for key in STAT_KEYS}

    def _norm_delta_pose(self, dp: Tensor) -> Tensor:
        return (dp - self.delta_pose_mean) / self.delta_pose_std

    def _norm_action(self, a: Tensor) -> Tensor:
        return (a - self.action_mean) / self.action_std

    def _unnorm_action(self, a: Tensor) -> Tensor:
        return a * self.action_std + self.action_mean

    @property
    def device(self) -> torch.device:
        return self.action_mean.device

    @property
    def n_parameters(self) -> int:
        return sum(p.numel() for p in self.parameters())

    # ------------------------------------------------------------------ training
    def forward(self, batch: dict[str, Tensor]) -> tuple[Tensor, dict[str, float]]:
        """Training objective.

        Args:
            batch: ``image`` (B, 4, H, W), ``delta_pose`` (B, 6), ``action`` (B, k, 6),
                ``action_is_pad`` (B, k) bool; ``visible`` (B,) (the target's visible fraction,
                NaN where unknown) for the visible-fraction head; ``target`` (B, 3) (where the
                target is, scaled; NaN rows unknown) for the target head; with a done head also
                ``done`` (B,) (1 = the view of this sample is ideal).
        Returns:
            loss and its parts {"loss", "l1", "kl"} (and "done", "visible", "target").
        """
        dp = self._norm_delta_pose(self._delta_pose_input(batch["delta_pose"]))  # (B, 6)
        target = self._norm_action(batch["action"])  # (B, k, 6)
        is_pad = batch["action_is_pad"]  # (B, k)
        pred, mu, logvar, done, seen, where = self.model.forward_train_all(batch["image"], dp, target, is_pad)  # (B, k, 6), (B, L) x2, (B,) x2, (B, 3)
        return act_loss(pred, target, is_pad, mu, logvar, self.config.kl_weight, done, batch.get("done"),
                        self.config.done_weight, seen, batch.get("visible"), self.config.visible_weight,
                        where, batch.get("target"), self.config.target_weight)

    def _delta_pose_input(self, dp: Tensor) -> Tensor:
        """Δp as the network sees it: zero when the config does not use it."""
        return dp if self.config.use_delta_pose else torch.zeros_like(dp)

    @torch.no_grad()
    def inference_l1(self, batch: dict[str, Tensor]) -> float:
        """Masked L1 (normalised units) of the z = 0 predictions: the error at deployment."""
        dp = self._norm_delta_pose(self._delta_pose_input(batch["delta_pose"]))  # (B, 6)
        target = self._norm_action(batch["action"])  # (B, k, 6)
        pred = self.model.forward_inference(batch["image"], dp)  # (B, k, 6)
        valid = (~batch["action_is_pad"].bool()).to(pred.dtype)[..., None]  # (B, k, 1)
        return float((torch.abs(pred - target) * valid).sum() / (valid.sum() * pred.shape[-1]).clamp_min(1.0))

    # ------------------------------------------------------------------ inference
    @torch.inference_mode()
    def predict_action_chunk(self, image: Tensor, delta_pose: Tensor) -> Tensor:
        """(B, 4, H, W) + (B, 6) -> (B, k, 6) actions in m/s and rad/s, z = 0. Runs the network
        in its current mode: call ``.eval()`` first (``select_action`` does)."""
        return self.predict_with_done(image, delta_pose)[0]

    @torch.inference_mode()
    def predict_with_done(self, image: Tensor, delta_pose: Tensor) -> tuple[Tensor, Tensor | None]:
        """:meth:`predict_action_chunk` plus P(ideal view) (B,) from the done head (None without one)."""
        dp = self._norm_delta_pose(self._delta_pose_input(delta_pose.to(self.device, torch.float32)))  # (B, 6)
        pred, done = self.model.forward_inference_with_done(image.to(self.device, torch.float32), dp)  # (B, k, 6), (B,)
        return self._unnorm_action(pred), (torch.sigmoid(done) if done is not None else None)

    def reset(self) -> None:
        """Start an episode: forget the chunks and (with ``previous_frame``) the frame of the last one."""
        self.ensembler.reset()
        self._previous_frame = None

    def select_action(self, rgb: np.ndarray, depth: np.ndarray, delta_pose) -> np.ndarray:
        """One control step: preprocess, predict a chunk, ensemble. Switches to eval mode.

        Args:
            rgb: (H, W, 3) uint8; depth: (H, W) metres with NaN; delta_pose: (6,).
        Returns:
            (6,) float64 twist, m/s and rad/s in the camera's optical frame.
        """
        if self.training:
            self.eval()
        frame = preprocess_rgbd(rgb, depth, self.config)  # (4, H, W)
        if self.config.previous_frame:  # this frame and the one before (this one at the episode's start)
            before = frame if self._previous_frame is None else self._previous_frame
            self._previous_frame = frame
            frame = np.concatenate([frame, before])  # (8, H, W)
        image = torch.from_numpy(frame)[None]  # (1, C, H, W)
        dp = torch.from_numpy(_check_delta_pose(delta_pose))[None]  # (1, 6)
        chunk, done = self.predict_with_done(image, dp)
        self.last_done_probability = None if done is None else float(done[0])
        return self.ensembler.update(chunk[0].cpu().numpy())  # (k, 6) -> (6,)


# --------------------------------------------------------------------------- checkpoints
def _plain(obj, path) -> object:
    """JSON-compatible copy (what weights_only loading accepts), numpy values and paths converted."""
    try:
        return json.loads(json.dumps(obj, default=plain))
    except (TypeError, ValueError) as err:
        raise CheckpointError(f"{path}: extra checkpoint data must be plain JSON-like values ({err})") from err


def save_checkpoint(path: str | Path, policy: ACTPolicy, extra: dict | None = None) -> Path:
    """Write the policy (config, stats, weights, ``extra``) to ``path`` atomically."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {
        "kind": CHECKPOINT_KIND,
        "format_version": FORMAT_VERSION,
        "config": policy.config.to_dict(),
        "stats": {k: torch.from_numpy(v) for k, v in policy.get_stats().items()},
        "state_dict": {k: v.detach().cpu().clone() for k, v in policy.model.state_dict().items()},
        "extra": _plain(extra or {}, path),
    }
    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    torch.save(payload, tmp)
    tmp.replace(path)  # never a half-written checkpoint under the real name
    return path


def load_checkpoint(path: str | Path, device: str | torch.device = "cpu") -> ACTPolicy:
    """Read a checkpoint written by :func:`save_checkpoint`; the policy comes back in eval mode.

    Raises:
        CheckpointError: missing, truncated or foreign file, another format_version, or
            weights that do not fit the stored config.
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: checkpoint file not found")
    from ..common.torchfiles import load_weights_only, refusal
    try:
        payload = load_weights_only(path)
    except Exception as err:  # torch raises RuntimeError, UnpicklingError, EOFError, ... by cause
        # never torch's own text: it advises weights_only=False, which runs a malicious file's code
        raise CheckpointError(f"{path}: not a readable ACT checkpoint this package wrote: {refusal(err)}") from err
    if not isinstance(payload, dict) or payload.get("kind") != CHECKPOINT_KIND:
        kind = payload.get("kind") if isinstance(payload, dict) else type(payload).__name__
        raise CheckpointError(f"{path}: not a harvest_view_planning ACT checkpoint (kind {kind!r}, "
                              f"expected {CHECKPOINT_KIND!r})")
    version = payload.get("format_version")
    if version != FORMAT_VERSION:
        raise CheckpointError(f"{path}: checkpoint format_version {version!r}, this code reads {FORMAT_VERSION}; "
                              f"retrain with this version")
    missing = [k for k in ("config", "stats", "state_dict") if k not in payload]
    if missing:
        raise CheckpointError(f"{path}: checkpoint lacks {', '.join(missing)}")
    try:
        config = from_dict(ACTConfig, payload["config"])
    except ConfigError as err:
        raise CheckpointError(f"{path}: stored config is invalid: {err}") from err
    policy = ACTPolicy(config)
    try:
        policy.set_stats(payload["stats"])
        policy.model.load_state_dict(payload["state_dict"], strict=True)
    except (ValueError, RuntimeError, TypeError) as err:
        detail = str(err).strip().splitlines()[0]
        raise CheckpointError(f"{path}: weights do not fit the stored config: {detail}") from err
    policy.extra = dict(payload.get("extra") or {})
    return policy.to(device).eval()


# --------------------------------------------------------------------------- planner
@contextlib.contextmanager
def _torch_threads(n: int | None):
    prev = torch.get_num_threads()
    if n is None or n == prev:
        yield
        return
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(prev)


#: below this linear speed (m/s) a twist is the network holding still, not a creep to speed up
CREEP_MIN_MPS = 1e-4


class ActPlanner:
    """The learned planner for the episode runner and planner_node.

    Stop rule: with a done head (``config.done_head``), when P(ideal view) from the image exceeds
    ``done_threshold`` for ``done_patience`` consecutive steps (and, with ``done_max_twist``, the
    network's own twist norm stays below it: the image looks ideal *and* the policy wants to
    hold); without one, when the twist's norm
    (m/s and rad/s together) stays below ``stop_threshold`` for ``stop_patience`` consecutive
    steps. With ``done_run_on`` N > 0 the rule, once fired, lets the policy drive on for N more
    steps (its twists as they come) before the stop. From then on every step returns exactly zero
    and :meth:`done` is true.

    After a refused action (``obs.last_action_ok`` false: the arm did not move, so Δp is zero and
    the image unchanged, and the network would send the same twist again) the twist is scaled by
    ``config.refusal_backoff`` for every refusal in a row, so that an IK swing near a singularity
    is not re-sent unchanged (1, the default of older checkpoints, re-sends it). With
    ``config.refusal_hold_steps`` N > 0 the backed-off scale is then kept for N executed actions
    before each step back up, rather than returning to the full twist at the first one.
    """

    name = "act"

    def __init__(self, policy: ACTPolicy | str | Path, device: str | torch.device = "cpu",
                 num_threads: int | None = 1, temporal_ensemble: bool | None = None, stop: bool = True):
        """
        Args:
            policy: a policy or a checkpoint path.
            device: where the network runs (CPU by default: one small image at 10 Hz).
            num_threads: torch CPU threads during :meth:`act` (restored afterwards); ``None``
                leaves torch's setting. One by default: next to the simulator or other nodes on
                a small machine, more threads made single steps take up to a second (measured
                on 2 cores: 5 ms at p50 with 1 thread; 13 ms to 1 s with 2).
            temporal_ensemble: ensemble overlapping chunks (True) or execute the newest chunk's
                first action (False); ``None`` keeps the checkpoint's setting.
            stop: False: never declare the view reached (``hvp tune-stop`` records what each
                step's stop rule would have seen: ``last_step``).
        """
        if num_threads is not None and (not isinstance(num_threads, int) or num_threads < 1):
            raise ValueError(f"num_threads must be a positive integer or None, got {num_threads!r}")
        self.num_threads = num_threads
        if not isinstance(policy, ACTPolicy):
            policy = load_checkpoint(policy, device)
        self.policy = policy.to(device).eval()
        if temporal_ensemble is not None and bool(temporal_ensemble) != policy.config.temporal_ensemble:
            c = policy.config
            c.temporal_ensemble = bool(temporal_ensemble)
            policy.ensembler = TemporalEnsembler(c.chunk_size, c.ensemble_decay, c.temporal_ensemble)
        self.config = policy.config
        self.stop = bool(stop)
        #: what the stop rule saw at the last act(): P(ideal view) (None without a done head) and
        #: the policy's own twist norm (before any refusal back-off)
        self.last_step: dict = {}
        self._warm_up()
        self._clear_episode()

    def _warm_up(self) -> None:
        """One forward pass on a blank frame, then a fresh episode: torch's first call in a process
        costs about 0.1 s of CPU (measured: 118 ms, then 20 ms), which would otherwise count as the
        first episode's thinking time (its ``compute_overflow_s``) and make one process's rows
        differ from another's."""
        w, h = self.image_size
        with _torch_threads(self.num_threads):
            self.policy.select_action(np.zeros((h, w, 3), np.uint8), np.full((h, w), np.nan, np.float32),
                                      np.zeros(6))
        self.policy.reset()

    @property
    def image_size(self) -> tuple[int, int]:
        """(width, height) of the policy's input images."""
        return self.config.image_width, self.config.image_height

    def reset(self, sim=None, reset=None) -> None:
        """Start an episode. ``sim`` and ``reset`` are ignored: a learned policy must not use
        privileged state."""
        self.policy.reset()
        self._clear_episode()

    def _clear_episode(self) -> None:
        """The planner's per-episode state, as at the start of one."""
        self._below = 0  # steps in a row the stop rule has held
        self._done = False
        self._run_on: int | None = None  # steps left to drive after the rule fired
        self._backoffs = 0  # refusal back-offs in force (see _refusal_scale)
        self._executed = 0  # executed actions since the back-off last changed
        self.last_action = np.zeros(ACTION_DIM)

    def act(self, obs) -> np.ndarray:
        """(6,) twist for an :class:`~harvest_view_planning.episodes.episode.Observation` (rgb, depth,
        delta_pose, last_action_ok)."""
        if self._done:
            return np.zeros(ACTION_DIM)
        with _torch_threads(self.num_threads):
            twist = self.policy.select_action(obs.rgb, obs.depth, obs.delta_pose)  # (6,)
        p_done = self.policy.last_done_probability
        norm = float(np.linalg.norm(twist))
        self.last_step = {"p_done": p_done, "twist_norm": norm}
        if p_done is not None:
            below = p_done > self.config.done_threshold and (
                self.config.done_max_twist <= 0 or norm < self.config.done_max_twist)
        else:
            below = norm < self.config.stop_threshold
        self._below = self._below + 1 if below else 0
        floor = self.config.creep_floor_mps
        if floor > 0 and (p_done is None or p_done <= self.config.done_threshold):
            speed = float(np.linalg.norm(twist[:3]))
            if CREEP_MIN_MPS < speed < floor:
                twist = twist * (floor / speed)
        twist = twist * self._refusal_scale(getattr(obs, "last_action_ok", True))
        patience = self.config.done_patience if p_done is not None else self.config.stop_patience
        if self._below >= patience and self.stop and self._run_on is None:
            self._run_on = int(self.config.done_run_on)
        if self._run_on is not None:
            if self._run_on == 0:
                self._done = True
                twist = np.zeros(ACTION_DIM)
            else:
                self._run_on -= 1
        self.last_action = twist
        return twist

    def _refusal_scale(self, last_ok: bool) -> float:
        """The back-off factor of this step's twist: ``refusal_backoff`` once more for each refusal
        (down to its tenth power); after an executed action it is raised again by one
        ``refusal_backoff`` every ``refusal_hold_steps`` executed actions (0: at once, back to 1)."""
        c = self.config
        if not last_ok:
            self._backoffs = min(self._backoffs + 1, 10)
            self._executed = 0
        elif self._backoffs:
            self._executed += 1
            if c.refusal_hold_steps == 0:
                self._backoffs = 0
            elif self._executed >= c.refusal_hold_steps:
                self._backoffs -= 1
                self._executed = 0
        return c.refusal_backoff ** self._backoffs

    def done(self) -> bool:
        return self._done
