# Candidate (issues 12 and 18, session 13): the shipped motion's recipe (act_800.yaml) at 1.5x the
# input resolution, 192x144 instead of 128x96, on the same 800 DART demonstrations recorded again
# at that size (hvp collect ... --image-size 192x144: the same trajectories, the expert does not
# look at the images). At 128x96 the pepper is some 30 px across in an ideal view, so the last 5 %
# of it a leaf may cover is a strip one or two pixels wide. The image shift scales with the size.
# Keys not given keep config/act.yaml's.
image_width: 192
image_height: 144
done_head: true
done_weight: 1.0
done_threshold: 0.8
done_patience: 3
done_max_twist: 0.05
delta_pose_dropout: 0.5
delta_pose_noise: 0.2
augment_shift_px: 6
augment_colour: 0.2
augment_depth_noise_m: 0.005
refusal_backoff: 0.5
steps: 10000
done_head_input: grid
