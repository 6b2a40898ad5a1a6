# Candidate (issue 12; session 12): act_done_crops.yaml (the shipped stop rule's recipe: the done head
# alone, trained_parts: done_head, on the frozen motion of runs/train_800_s1) with 335 more true-DAgger
# episodes of that policy: seeds 2300-2499 pepper static and 2600-2734 nine crops static (hvp collect
# --dagger runs/train_800_s1/policy_last.pt --episodes 200 --crop pepper --seed 2300 --workers 2, and
# --episodes 135 --crop all --seed 2600), on top of the shipped head's data (make model's DONE_DATA).
# Session 11's head with a backbone of its own fitted its training episodes (done cross-entropy 0.08) far better than held-out ones (0.33): more
# of the states the policy itself reaches, where its false stops happen, is what this adds.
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
done_head_input: grid
dagger_action_labels: false
trained_parts: done_head
lr: 3.0e-4
steps: 4000
