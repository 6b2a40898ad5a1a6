# Candidate (issue 12, item 4; session 10): the shipped pepper policy's stop rule taught the nine crops.
# hvp train --init runs/train_800_s1/policy_last.pt (session 8's shipped weights, as make model makes
# them; models/act_pepper.pt is now this recipe's result) with trained_parts: done_head: only the done
# head learns, every other weight and batch-norm statistic stays the init's, so the motion (and with
# it every "reached" figure) is session 8's bit for bit. Data: the 800 pepper DART demos, 270 DART
# demos of the nine crops (seeds 1400-1534 static, 1600-1734 sway+offset) and 370 true-DAgger episodes
# of the pepper policy (seeds 1800-1934 nine crops static, 2000-2134 nine crops sway+offset, 2200-2299
# pepper static): the states it reaches itself, with the ground truth's ideal view as the done label;
# their expert action labels are unused (dagger_action_labels: false, and the motion is frozen anyway).
# `make model` runs the whole chain. Keys not given keep config/act.yaml's.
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
