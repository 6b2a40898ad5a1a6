# Candidate (issues 12 and 18, session 8): act_800.yaml with a backbone that sees more: stride 16
# (layer4 keeps its input's size), so the transformer and the done head read a 6x8 map of the
# 96x128 image instead of 3x4 (a leaf edge over the fruit is then a cell of its own).
# Keys not given keep config/act.yaml's.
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
backbone_stride: 16
