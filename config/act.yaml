# ACT view-planning policy (harvest_view_planning.act.ACTConfig): `hvp train --config config/act.yaml`.
# Every key is optional; unknown keys are refused. The trained checkpoint carries its own copy,
# so the planner needs only the checkpoint.

# --- Action chunking and temporal ensemble (the paper: k = 5, m = 0.01)
chunk_size: 5                 # k actions predicted per step
temporal_ensemble: false      # false: execute the first action of the newest chunk (measured better
                              # here than the paper's ensemble: 152 vs 135 of 200 unseen scenes)
ensemble_decay: 0.01          # m in w_i = exp(-m i); i = 0 is the prediction made this step

# --- Observation: RGB-D at the policy resolution (the simulator renders it at this size)
image_width: 128
image_height: 96
image_channels: 4             # RGB + depth
max_depth_m: 3.0              # depth is clipped to [0, max_depth_m] and scaled to [0, 1]; no return -> 0

# --- Network: a ResNet-18 layout (BasicBlock, [2, 2, 2, 2]) of base width backbone_width
backbone_width: 16            # torchvision's resnet18 is 64 (11 M parameters, 44 MB)
backbone_stride: 32           # 32 (ResNet's: a 3x4 map of 96x128 images) or 16 (layer4 keeps the size: 6x8)
hidden_dim: 128               # transformer width
n_heads: 4
n_encoder_layers: 2           # transformer encoder over [z, dp, image tokens]
n_decoder_layers: 2           # transformer decoder with k learned queries; every layer is used
n_vae_encoder_layers: 2       # CVAE encoder over [CLS, dp, k actions] (training only)
feedforward_dim: 256
dropout: 0.1
pre_norm: false               # post-norm as in ACT/DETR
latent_dim: 32                # style variable z; z = 0 at inference

# --- Loss: L1 on normalised actions (masked past the episode end) + kl_weight * KL
kl_weight: 10.0

# --- Optimisation (AdamW)
lr: 1.0e-4
lr_backbone: 1.0e-4
lr_schedule: constant         # or cosine: half a cosine from lr at step 1 to lr * lr_final_fraction at the last
lr_final_fraction: 0.0
ema_decay: 0.0                # > 0 (e.g. 0.999): checkpoints hold a moving average of the weights, not the last step's
weight_decay: 1.0e-4
grad_clip_norm: 10.0
batch_size: 32
steps: 3000
val_fraction: 0.1             # share of episodes held out (by episode) for the validation loss
val_every: 250                # steps between validation passes; the best one is kept
seed: 0

# --- Stop rule of the planner: the view is reached when the commanded twist stays small
# The expert's smallest moving step is 0.011 (it creeps at 0.014-0.02 just before the ideal
# view, then sends exactly zero), so the threshold sits at half of that.
stop_threshold: 0.005         # Euclidean norm of the 6-vector (m/s and rad/s)
stop_patience: 3              # consecutive steps below the threshold
