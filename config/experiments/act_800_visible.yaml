# Candidate (issues 12 and 18, session 8): act_800.yaml plus an auxiliary head that regresses the
# target's visible fraction (the dataset's ground truth, training only) from the done head's
# features: where the policy fails it holds still at 71-91 % visible, as if done, so the features
# must separate 0.9 from 0.95; a graded signal there that the binary ideal-view label lacks.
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
visible_weight: 1.0
