# teleop parameters (loaded into ~ by launch/teleop.launch). One key press = one ViewAction.
# Speeds: a translation key sends linear_step_mps x speed scale, a rotation key
# angular_step_rad_s x speed scale; e/q multiply/divide the scale by speed_factor within
# [min_speed_scale, max_speed_scale], and never past the speed caps below.
linear_step_mps: 0.05          # translation speed at scale 1 (m/s)
angular_step_rad_s: 0.25       # rotation speed at scale 1 (rad/s)
speed_factor: 1.25             # e: scale x 1.25, q: scale / 1.25 (must be > 1)
min_speed_scale: 0.2
max_speed_scale: 2.0
initial_speed_scale: 1.0
duration_s: 0.1                # ViewAction.duration: each key moves for this long (<= 1.0 s)
max_linear_speed_mps: 0.10     # caps; at most the MotionLimits defaults (config/ik.yaml)
max_angular_speed_rad_s: 0.5
# ViewAction header and the episode recorder
frame_id: camera_color_optical_frame   # z forward, x right, y down
source: teleop
recorder_ns: recorder          # Enter -> <recorder_ns>/stop, Backspace/z -> <recorder_ns>/discard (std_srvs/Trigger)
service_timeout_s: 0.5         # a recorder service not there within this: warn and go on
status_line: true              # print visible_fraction / ideal_view (sim/target_visibility) after each key
