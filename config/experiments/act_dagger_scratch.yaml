# From scratch on the aggregate (issues 12 and 18, session 6): as act_closed_loop_grid.yaml (the
# shipped recipe, 8000 steps), on the 400 demonstrations plus 200 true-DAgger episodes of the
# shipped policy (hvp collect --dagger), which teach the done head only (dagger_action_labels:
# false). Fine-tuning the shipped checkpoint for 3000 more steps lost 6 points of reach on val even
# on the demonstrations alone, so DAgger data is judged here from scratch instead.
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
steps: 8000
done_head_input: grid
dagger_action_labels: false
