# Candidate (issue 12, session 11): act_done_crops.yaml (the shipped recipe) with a stricter done label: a
# view counts as done only when at least 97 % of the target shows (the ideal view needs 95 %), so that the
# head learns to fire well inside the ideal region (7 of 10 val misses of the shipped policy were its
# false positives at 77-95 % visible). Same data, init and steps; keys not given keep config/act.yaml's.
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
done_head_input: grid
dagger_action_labels: false
trained_parts: done_head
lr: 3.0e-4
steps: 4000
done_min_visible: 0.97
