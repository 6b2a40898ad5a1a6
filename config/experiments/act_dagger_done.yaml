# DAgger for the stop (issues 12 and 18, session 6): fine-tune the shipped policy (hvp train --init) on
# its 400 demonstrations plus the states it visits itself (hvp collect --dagger), those teaching
# the done head only (dagger_action_labels: false): what an ideal view looks like in the states
# the policy reaches, where it stopped short in session 5. Motion stays learnt from the demos
# (act_dagger_grid.yaml, with the expert's labels for motion too, did worse on val).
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
steps: 3000
dagger_action_labels: false
done_head_input: grid
