# ik_node parameters; the same limits apply to the in-process episode runner (MotionLimits).
base_frame: base_link
camera_frame: camera_color_optical_frame
settle_s: 0.05                 # after a motion's planned end, the next command starts from tf again
limits:
  max_linear_speed_mps: 0.10   # camera speed limits; faster twists are scaled down, direction kept
  max_angular_speed_rad_s: 0.5
  max_duration_s: 1.0          # a ViewAction lasting longer is refused
  max_age_s: 0.5               # a ViewAction stamped longer ago is stale and refused
  max_future_s: 0.05           # ... or stamped this far in the future
  max_joint_step_rad: 0.35     # an IK solution moving any joint further in one command is a swing
  joint_speed_fraction: 0.9    # of the URDF velocity limits (3.14 rad/s) when timing a motion
  rigid_frames: [tool0, camera_link]   # accepted frame_ids besides the optical frame
ik:
  max_iterations: 500
  restarts: 12
  restart_spread_rad: 1.0
  position_tolerance_m: 1.0e-5
  orientation_tolerance_rad: 1.0e-4
  random_seed: 0
