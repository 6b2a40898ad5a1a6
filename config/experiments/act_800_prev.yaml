# Candidate (issues 12 and 18, session 21): as act_800_nodp.yaml (no Δp input), with the frame
# before stacked on this one (previous_frame: true), so that how the camera moves is read from
# the images, not from a pose change a network can copy: the frozen-first-frame ablation then
# shows a camera at rest. Keys not given keep config/act.yaml's.
done_head: true
done_weight: 1.0
done_threshold: 0.8
done_patience: 3
done_max_twist: 0.05
use_delta_pose: false
previous_frame: true
delta_pose_dropout: 0.0
delta_pose_noise: 0.0
augment_shift_px: 4
augment_colour: 0.2
augment_depth_noise_m: 0.005
refusal_backoff: 0.5
steps: 10000
done_head_input: grid
