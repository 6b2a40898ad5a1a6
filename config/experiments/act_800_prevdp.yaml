# Candidate (issues 12 and 18, session 21): the shipped motion's recipe (act_800.yaml: Δp with
# dropout 0.5 and noise) with the frame before stacked on this one (previous_frame: true): more
# of what the stream shows, beside the pose change. Keys not given keep config/act.yaml's.
done_head: true
done_weight: 1.0
done_threshold: 0.8
done_patience: 3
done_max_twist: 0.05
previous_frame: true
delta_pose_dropout: 0.5
delta_pose_noise: 0.2
augment_shift_px: 4
augment_colour: 0.2
augment_depth_noise_m: 0.005
refusal_backoff: 0.5
steps: 10000
done_head_input: grid
