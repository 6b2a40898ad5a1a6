# Candidate (issues 12 and 18, session 11): the shipped motion recipe (act_800.yaml, 800 pepper DART
# demos) trained from scratch with the expert's labels of the states the policy itself visits.
# Data: the 800 demos plus 311 true-DAgger pepper episodes (hvp collect --dagger): session 8's policy
# on seeds 2200-2299 (data/pepper_dagger_s2200, static) and session 6's rounds (static and
# sway+offset). Unlike act_dagger_scratch.yaml, the DAgger episodes' expert labels train the motion
# too (dagger_action_labels: true): 6 of the 8 val misses of the shipped policy end creeping at
# 2-9 mm/s short of the ideal view, states the demonstrations never show and DAgger labels with
# "keep going". Same 10000 steps as act_800.yaml. Keys not given keep config/act.yaml's.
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
dagger_action_labels: true
