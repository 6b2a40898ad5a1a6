# DAgger rounds (issues 12 and 18, session 6): fine-tune the shipped policy (hvp train --init) on
# its 400 demonstrations plus the states it visits itself, every one labelled by the expert
# (hvp collect --dagger). As act_closed_loop_grid.yaml, fewer steps: the weights start trained.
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
steps: 4000
done_head_input: grid
