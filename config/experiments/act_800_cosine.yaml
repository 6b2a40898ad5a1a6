# Candidate (issues 12 and 18, session 15): act_800.yaml with the learning rate annealed by half a
# cosine to zero at the last step instead of held constant. Session 6's control found that 3000
# more steps at the constant rate from the shipped checkpoint cost 6 points of reach: where a
# constant rate leaves the weights is noisy. Keys not given keep config/act.yaml's.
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
lr_schedule: cosine
lr_final_fraction: 0.0
