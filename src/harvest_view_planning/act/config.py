"""Hyper-parameters of the ACT policy, validated on construction.

Defaults follow the paper (k = 5, beta = 10, m = 0.01) with a network sized for one CPU core at
10 Hz and a checkpoint of a few MB: a ResNet-18 layout of base width 16 instead of torchvision's
64 (which alone is 11 M parameters, 44 MB, and cannot be downloaded pretrained here anyway).
Load from YAML with ``load_config(ACTConfig, "config/act.yaml")``.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

from ..world.config import load_config, require

#: Dimensions of the pose change Δp and of an action (x, y, z, roll, pitch, yaw).
STATE_DIM = 6
ACTION_DIM = 6
#: The checkpoint file hvp train writes into its run folder (here, so torch-free code can name it).
CHECKPOINT_NAME = "policy.pt"


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_num(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


@dataclass
class ACTConfig:
    # Action chunking and temporal ensemble
    chunk_size: int = 5  # k
    # Off by default, unlike the paper: on 200 unseen pepper scenes the shipped policy reached the
    # ideal view in 152 with the newest chunk's first action and 135 with the ensemble (which
    # averages predictions up to 0.4 s old and lags the closed loop); docs/BENCHMARKS.md.
    temporal_ensemble: bool = False
    ensemble_decay: float = 0.01  # m in w_i = exp(-m i)

    # Observation
    image_width: int = 128
    image_height: int = 96
    image_channels: int = 4  # RGB + depth
    max_depth_m: float = 3.0

    # Network
    backbone_width: int = 16  # base width of the ResNet-18 layout (torchvision: 64)
    backbone_stride: int = 32  # 32 (ResNet's) or 16: layer4 keeps the size, 4x the image tokens
    hidden_dim: int = 128
    n_heads: int = 4
    n_encoder_layers: int = 2
    n_decoder_layers: int = 2
    n_vae_encoder_layers: int = 2
    feedforward_dim: int = 256
    dropout: float = 0.1
    pre_norm: bool = False
    latent_dim: int = 32

    # Loss
    kl_weight: float = 10.0  # beta

    # "Done" head: P(ideal view) from the image features alone (pooled backbone map), trained
    # with binary cross-entropy on the dataset's ground-truth ideal-view labels; the planner's
    # stop rule when present (ground truth labels training data only, never the planner).
    done_head: bool = False
    done_weight: float = 1.0  # weight of the done head's cross-entropy in the loss
    done_threshold: float = 0.5  # stop when P(ideal view) exceeds this ...
    done_patience: int = 2  # ... for this many consecutive steps
    done_max_twist: float = 0.0  # > 0: ... while the policy's own twist norm stays below this (it wants to hold)
    # Once the rule has fired, the policy drives on for this many more steps before it stops: the head
    # tends to fire as the view turns ideal while the arm is still approaching, on the region's edge,
    # and the motion goes on into it. 0 (older checkpoints): stop at once
    done_run_on: int = 0
    # > 0: the done label also needs this visible fraction (stricter than an ideal view's 0.95),
    # so that the head fires well inside the ideal region, not on its edge
    done_min_visible: float = 0.0
    # What the done head reads: "pool" (the backbone map averaged over the image: what is there) or
    # "grid" (the whole map, cell by cell: also where, e.g. a leaf edge over the fruit at the centre)
    # or "grid+layer3" (that and layer3's map, four times the cells at half the channels) or "own"
    # (a backbone of its own, the same layout, its map cell by cell: features learnt for the stop
    # alone; about 3 MB more checkpoint and a second backbone pass per step)
    done_head_input: str = "pool"
    # > 0: an auxiliary head regresses the target's visible fraction (ground truth, training only)
    # from the same image features as the done head, with this weight on its soft cross-entropy:
    # a graded signal near the ideal view's 0.95 that a binary label lacks. Not used at inference.
    visible_weight: float = 0.0
    # > 0: an auxiliary head reads the transformer encoder's output (what the action decoder attends
    # to) and regresses where the target is in the camera frame at this step, its image position
    # and distance (episodes/targets.py; ground truth, training only), with this weight on its
    # Huber loss: the features the decoder reads must carry where the fruit is now. Not used at
    # inference.
    target_weight: float = 0.0
    # False: DAgger episodes (hvp collect --dagger: the policy's own states, labelled by the
    # expert) train the done head only, on what the image shows in the states the policy reaches;
    # their action labels are masked out, so the motion is learnt from demonstrations alone
    dagger_action_labels: bool = True
    # What training changes: "all" (every weight), or "done_head" (the stop rule alone: with
    # hvp train --init, every other weight and the backbone's batch-norm statistics stay the
    # checkpoint's, so the motion is bit for bit the initial policy's and only when it stops moves)
    trained_parts: str = "all"

    # Inputs and augmentation (training only; a closed loop must read the image, not copy Δp)
    use_delta_pose: bool = True  # false: Δp is zero in training and at inference
    # True: the network also sees the frame before this one (at an episode's first step, this one
    # again), stacked as 4 more channels, so that how the camera moves can be read from the images
    # themselves; with the first frame frozen it then sees a camera at rest
    previous_frame: bool = False
    delta_pose_dropout: float = 0.0  # probability that a training sample's Δp is zeroed
    delta_pose_noise: float = 0.0  # Gaussian noise on Δp, in units of its dataset std
    augment_shift_px: int = 0  # random image shift (edge padding), up to this many pixels
    augment_colour: float = 0.0  # brightness/contrast jitter amplitude (0.2: x0.8..1.2, +-0.04)
    augment_depth_noise_m: float = 0.0  # Gaussian depth noise (m) on valid pixels, plus 1 % scale jitter

    # Optimisation
    lr: float = 1e-4
    lr_backbone: float = 1e-4
    # constant: lr throughout (the recipes so far); cosine: from lr at step 1 down to
    # lr * lr_final_fraction at the last step (both parameter groups), so the run ends where the
    # gradient noise has been annealed instead of wherever a constant rate leaves it
    lr_schedule: str = "constant"
    lr_final_fraction: float = 0.0
    # > 0: the checkpoints hold an exponential moving average of the weights (and of BatchNorm's
    # running statistics), updated after every step with this decay (warmed up as
    # min(decay, (1 + step) / (10 + step))), and validation judges the average; 0: the last weights
    ema_decay: float = 0.0
    weight_decay: float = 1e-4
    grad_clip_norm: float = 10.0  # 0 = no clipping
    batch_size: int = 32
    steps: int = 3000
    val_fraction: float = 0.1
    val_every: int = 250
    seed: int = 0

    # Stop rule of the planner
    stop_threshold: float = 0.005  # norm of the (6,) twist, m/s and rad/s together
    stop_patience: int = 3  # consecutive steps
    # After a refused action the twist is scaled by this per refusal in a row (1 = re-sent as is:
    # the arm did not move, so the image and Δp are unchanged and so is the network's output)
    refusal_backoff: float = 1.0
    # > 0: the backed-off scale is kept for this many executed actions after a refusal before it
    # is raised by 1 / refusal_backoff again (up to 1), instead of going back to 1 at the first
    # executed one: near a wrist singularity the full twist is refused, the halved one is not, and
    # going straight back to full made every other action a refusal. 0 (older checkpoints): at once
    refusal_hold_steps: int = 0
    # > 0: a twist whose linear speed is below this (m/s) while the view does not look ideal (the
    # done head's P(ideal) at or below done_threshold; without a done head, always) is scaled up to
    # it as a whole (the rotation too, so the motion limits may then clamp it), direction kept: the
    # network averages "hold" and "move on" near the goal into a creep that ends the budget just
    # short of the ideal view. Below 0.1 mm/s a twist is "hold", not a creep, and is left as it is.
    # 0 (older checkpoints): off
    creep_floor_mps: float = 0.0

    def __post_init__(self):
        for name, lo, hi in (("chunk_size", 1, 100), ("image_width", 16, 4096), ("image_height", 16, 4096),
                             ("backbone_width", 1, 512), ("hidden_dim", 8, 4096), ("n_heads", 1, 64),
                             ("n_encoder_layers", 1, 32), ("n_decoder_layers", 1, 32),
                             ("n_vae_encoder_layers", 1, 32), ("feedforward_dim", 8, 65536),
                             ("latent_dim", 1, 1024), ("batch_size", 1, 65536), ("steps", 1, 10_000_000),
                             ("val_every", 1, 10_000_000), ("stop_patience", 1, 10000),
                             ("done_patience", 1, 10000), ("done_run_on", 0, 1000), ("augment_shift_px", 0, 64),
                             ("refusal_hold_steps", 0, 1000)):
            v = getattr(self, name)
            require(_is_int(v) and lo <= v <= hi, f"act.{name} must be an integer in {lo}..{hi}, got {v!r}")
        require(self.backbone_stride in (16, 32), f"act.backbone_stride must be 16 or 32, got {self.backbone_stride!r}")
        require(self.image_channels == 4,
               f"act.image_channels must be 4 (RGB + depth, the dataset's layout), got {self.image_channels!r}")
        require(self.hidden_dim % self.n_heads == 0,
               f"act.hidden_dim ({self.hidden_dim}) must be divisible by act.n_heads ({self.n_heads})")
        require(self.hidden_dim % 4 == 0, f"act.hidden_dim must be a multiple of 4 (2-D sine positions), got {self.hidden_dim}")
        require(_is_int(self.seed) and self.seed >= 0, f"act.seed must be an integer >= 0, got {self.seed!r}")
        for name in ("temporal_ensemble", "pre_norm", "done_head", "use_delta_pose", "previous_frame",
                     "dagger_action_labels"):
            require(isinstance(getattr(self, name), bool), f"act.{name} must be true or false, got {getattr(self, name)!r}")
        for name in ("ensemble_decay", "max_depth_m", "dropout", "kl_weight", "lr", "lr_backbone", "weight_decay",
                     "grad_clip_norm", "val_fraction", "stop_threshold", "refusal_backoff", "creep_floor_mps", "done_weight", "done_threshold", "done_min_visible", "done_max_twist", "visible_weight", "target_weight",
                     "delta_pose_dropout", "delta_pose_noise", "augment_colour", "augment_depth_noise_m"):
            require(_is_num(getattr(self, name)), f"act.{name} must be a finite number, got {getattr(self, name)!r}")
        require(self.ensemble_decay >= 0, f"act.ensemble_decay must be >= 0, got {self.ensemble_decay!r}")
        require(0 < self.max_depth_m <= 100, f"act.max_depth_m must be in (0, 100], got {self.max_depth_m!r}")
        require(0 <= self.dropout < 1, f"act.dropout must be in [0, 1), got {self.dropout!r}")
        require(self.kl_weight >= 0, f"act.kl_weight must be >= 0, got {self.kl_weight!r}")
        require(0 < self.lr <= 1, f"act.lr must be in (0, 1], got {self.lr!r}")
        require(0 < self.lr_backbone <= 1, f"act.lr_backbone must be in (0, 1], got {self.lr_backbone!r}")
        require(self.lr_schedule in ("constant", "cosine"),
                f"act.lr_schedule must be constant or cosine, got {self.lr_schedule!r}")
        require(_is_num(self.lr_final_fraction) and 0 <= self.lr_final_fraction <= 1,
                f"act.lr_final_fraction must be in [0, 1], got {self.lr_final_fraction!r}")
        require(_is_num(self.ema_decay) and 0 <= self.ema_decay < 1,
                f"act.ema_decay must be in [0, 1), got {self.ema_decay!r}")
        require(self.weight_decay >= 0, f"act.weight_decay must be >= 0, got {self.weight_decay!r}")
        require(self.grad_clip_norm >= 0, f"act.grad_clip_norm must be >= 0, got {self.grad_clip_norm!r}")
        require(0 <= self.val_fraction < 1, f"act.val_fraction must be in [0, 1), got {self.val_fraction!r}")
        require(self.stop_threshold >= 0, f"act.stop_threshold must be >= 0, got {self.stop_threshold!r}")
        require(0 < self.refusal_backoff <= 1, f"act.refusal_backoff must be in (0, 1], got {self.refusal_backoff!r}")
        require(0 <= self.creep_floor_mps <= 1, f"act.creep_floor_mps must be in [0, 1], got {self.creep_floor_mps!r}")
        require(self.done_weight >= 0, f"act.done_weight must be >= 0, got {self.done_weight!r}")
        require(self.visible_weight >= 0, f"act.visible_weight must be >= 0, got {self.visible_weight!r}")
        require(self.target_weight >= 0, f"act.target_weight must be >= 0, got {self.target_weight!r}")
        require(self.done_max_twist >= 0, f"act.done_max_twist must be >= 0, got {self.done_max_twist!r}")
        require(0 <= self.done_min_visible <= 1, f"act.done_min_visible must be in [0, 1], got {self.done_min_visible!r}")
        require(self.done_head_input in ("pool", "grid", "grid+layer3", "own"),
                f"act.done_head_input must be pool, grid, grid+layer3 or own, got {self.done_head_input!r}")
        require(not (self.done_head_input == "own" and self.visible_weight > 0),
                "act.done_head_input: own has no visible-fraction head: set act.visible_weight to 0")
        require(not (self.done_head_input == "own" and self.previous_frame),
                "act.done_head_input: own reads one frame: set act.previous_frame to false")
        require(self.trained_parts in ("all", "done_head"),
                f"act.trained_parts must be all or done_head, got {self.trained_parts!r}")
        require(self.trained_parts != "done_head" or (self.done_head and self.done_weight > 0),
                "act.trained_parts: done_head needs act.done_head: true and act.done_weight > 0")
        require(0 < self.done_threshold < 1, f"act.done_threshold must be in (0, 1), got {self.done_threshold!r}")
        require(0 <= self.delta_pose_dropout <= 1,
                f"act.delta_pose_dropout must be in [0, 1], got {self.delta_pose_dropout!r}")
        for name in ("delta_pose_noise", "augment_colour", "augment_depth_noise_m"):
            require(0 <= getattr(self, name) <= 1, f"act.{name} must be in [0, 1], got {getattr(self, name)!r}")

    @property
    def input_channels(self) -> int:
        """Channels of the network's input: one RGB-D frame, or two with ``previous_frame``."""
        return self.image_channels * (2 if self.previous_frame else 1)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def load(cls, source: str | Path | dict | None) -> "ACTConfig":
        """From a YAML file, a mapping or ``None`` (the defaults)."""
        return load_config(cls, source)

    def replace(self, **changes) -> "ACTConfig":
        """A validated copy with ``changes`` applied."""
        return dataclasses.replace(self, **changes)
