# Candidate (issue 12, item 4; session 9): the shipped pepper policy fine-tuned (--init models/act_pepper.pt)
# on its 800 pepper DART demos plus 270 DART demos of all nine crops (seeds 1400-1534 static, 1600-1734
# sway+offset; --crop all), 4000 steps. Keys not given keep config/act.yaml's.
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
steps: 4000
done_head_input: grid
