# As act_closed_loop.yaml, with no Δp input at all (the image alone).
# Keys not given keep config/act.yaml's defaults.
done_head: true
done_weight: 1.0
done_threshold: 0.5
done_patience: 2
use_delta_pose: false
delta_pose_dropout: 0.0
delta_pose_noise: 0.0
augment_shift_px: 4
augment_colour: 0.2
augment_depth_noise_m: 0.005
refusal_backoff: 0.5
steps: 6000
