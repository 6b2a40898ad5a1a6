# Candidate (issues 12 and 18, session 22): act_800.yaml (the shipped motion's recipe, the same
# 800 DART demonstrations and 10000 steps) with an exponential moving average of the weights
# (ema_decay: 0.999, a horizon of about 1000 steps): the checkpoints hold the average, not wherever
# the constant learning rate leaves the last step. Keys not given keep config/act.yaml's.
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
ema_decay: 0.999
