# Candidate (issues 12 and 18, session 9): the shipped recipe (act_800.yaml) on 1200 DART demos:
# seeds 0-199, 600-799 and 1000-1199 static, 200-399, 800-999 and 1200-1399 sway+offset;
# 12000 steps for the larger set. Keys not given keep config/act.yaml's.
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
steps: 12000
done_head_input: grid
