# ACT for the closed loop (issues 12 and 18): trained on DART demonstrations
# (hvp collect --noise 1.5 --goal-depth 0.3), with a done head as the stop rule, Δp dropout and
# noise so that the network cannot copy its last motion, and image augmentation.
# Keys not given keep config/act.yaml's defaults.
done_head: true
done_weight: 1.0
done_threshold: 0.5
done_patience: 2
delta_pose_dropout: 0.5
delta_pose_noise: 0.2
augment_shift_px: 4
augment_colour: 0.2
augment_depth_noise_m: 0.005
refusal_backoff: 0.5
steps: 6000
