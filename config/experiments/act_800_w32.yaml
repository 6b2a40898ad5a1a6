# Candidate (issue 18, "an image backbone that sees more"; session 12): the 800-demonstration recipe
# (act_800.yaml, the shipped motion's) with a backbone twice as wide (32 channels at its first stage
# instead of 16: 4.2 M parameters against 1.9 M, about twice the training time). Session 9 found the
# motion and the done head fooled by the same views (a 90 %-visible fruit taken for 95 %); a finer
# map at the same width (act_800_s16.yaml) did not help, so this asks whether more features per cell do.
# hvp train --data data/pepper_dart200 --data data/pepper_dart_moving200 --data data/pepper_dart_s600
#   --data data/pepper_dart_moving_s800 --config config/experiments/act_800_w32.yaml --seed 1
# Keys not given keep config/act.yaml's.
backbone_width: 32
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
