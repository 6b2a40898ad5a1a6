# Candidate (issues 12 and 18, session 21): the shipped motion's recipe (act_800.yaml: 800 DART
# demos, grid done head, augmentation, 10000 steps) with no Δp input at all, so that every motion
# must be read from the current image: the frozen-first-frame ablation then repeats one action.
# Session 4 tried this on 200 demos (47/100 against 56 with Δp); never since on 800.
# Keys not given keep config/act.yaml's.
done_head: true
done_weight: 1.0
done_threshold: 0.8
done_patience: 3
done_max_twist: 0.05
use_delta_pose: false
delta_pose_dropout: 0.0
delta_pose_noise: 0.0
augment_shift_px: 4
augment_colour: 0.2
augment_depth_noise_m: 0.005
refusal_backoff: 0.5
steps: 10000
done_head_input: grid
