# Candidate (issues 12 and 18, session 5): act_closed_loop.yaml's recipe on twice the
# demonstrations, half of them on plants that move (hvp collect --disturbance sway+offset), so that
# a correction is visible only in the image; 8000 steps. Keys not given keep config/act.yaml's.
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
