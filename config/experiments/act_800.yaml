# Candidate (issues 12 and 18, session 7): act_closed_loop_grid.yaml (the shipped recipe) on twice the
# demonstrations (800 DART demos: seeds 0-199 and 600-799 static, 200-399 and 800-999 sway+offset),
# 10000 steps for the larger set. Keys not given keep config/act.yaml's.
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
