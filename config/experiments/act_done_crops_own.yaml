# Candidate (issue 12, session 11): act_done_crops.yaml (the shipped recipe) with a done head that reads a
# backbone of its own (done_head_input: own: the motion's ResNet-18 layout, its 3x4 grid cell by cell),
# trained for the stop alone from a fresh start, where the shipped head reads the motion's backbone.
# 7 of 10 val misses of the shipped policy were that head's false positives at 77-95 % visible.
# Same data and init; 8000 steps for a backbone learnt from scratch. Keys not given keep config/act.yaml's.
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
done_head_input: own
dagger_action_labels: false
trained_parts: done_head
lr: 3.0e-4
steps: 8000
