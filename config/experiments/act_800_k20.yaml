# Candidate (issues 12 and 18, session 26): act_800.yaml (the shipped motion's recipe, the same 800
# DART demonstrations and 10000 steps) with an action chunk of 20 steps (2 s) instead of 5. The
# planner still executes the first action of the newest chunk each step; the chunk only changes what
# training asks for: a plan to the end of most episodes, so the encoder must say how far there is
# still to go (which the image shows and Δp does not). Keys not given keep config/act.yaml's.
done_head: true
done_weight: 1.0
done_threshold: 0.8
done_patience: 3
done_max_twist: 0.05
delta_pose_dropout: 0.5
delta_pose_noise: 0.2
augment_shift_px: 4
augment_colour: 0.2
augment_depth_noise_m: 0.005
refusal_backoff: 0.5
steps: 10000
done_head_input: grid
chunk_size: 20
