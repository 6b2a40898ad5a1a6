# Candidate (issues 12 and 18, session 25): act_800.yaml plus an auxiliary head on the transformer
# encoder's output (the tokens the action decoder attends to) that regresses where the target is
# in this frame: its image position and distance (episodes/targets.py; ground truth, training
# only). The features the decoder reads must carry where the fruit is now, which servoing needs
# and nothing else in the loss asks for. Keys not given keep config/act.yaml's.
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
target_weight: 1.0
