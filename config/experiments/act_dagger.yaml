# A DAgger round on top of act_closed_loop.yaml (hvp train --init its checkpoint): the same
# network, inputs and augmentation; fine-tuned on the DART demonstrations plus recovery
# episodes collected with the closed-loop policy, and with a stricter done label (the view ideal
# and at least 97 % visible) so that the head fires inside the ideal region, not on its edge.
done_head: true
done_weight: 1.0
done_threshold: 0.5
done_patience: 2
done_min_visible: 0.97
delta_pose_dropout: 0.5
delta_pose_noise: 0.2
augment_shift_px: 4
augment_colour: 0.2
augment_depth_noise_m: 0.005
refusal_backoff: 0.5
steps: 3000
