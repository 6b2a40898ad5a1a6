# ik_node parameters; the same limits apply to the in-process episode runner (MotionLimits).
base_frame: base_link                    # the chain IK solves, read from robot_description (the packaged
camera_frame: camera_color_optical_frame  # URDF when there is none); tf is looked up along it
log_period_s: 10.0             # a repeating refusal is logged once, then counted once per this period
await_clock_s: 0.2             # a ViewAction stamped up to this far ahead of ik_node's clock waits for it (clock skew
                               # between nodes on /clock); further ahead than that, limits/max_future_s refuses it
limits:
  max_linear_speed_mps: 0.10   # camera speed limits; faster twists are scaled down, direction kept
  max_angular_speed_rad_s: 0.5
  max_duration_s: 1.0          # a ViewAction lasting longer is refused
  max_age_s: 0.5               # a ViewAction stamped longer ago is stale and refused
  max_future_s: 0.05           # ... or stamped this far in the future
  max_joint_step_rad: 0.35     # an IK solution moving any joint further in one command is a swing
  joint_speed_fraction: 0.9    # of the URDF velocity limits (3.14 rad/s) when timing a motion
  max_speed_factor: 100.0      # a twist over this many times the limits (1e308, a unit error) is refused, not clamped
  rigid_frames: [tool0, camera_link]   # accepted frame_ids besides the optical frame
queue:                         # ViewActions run back to back in time, never faster than the limits
  max_queue_s: 0.2             # an action that would wait longer behind the queued motion is dropped (IkStatus.dropped)
  start_lead_s: 0.05           # motion from rest starts this long after now (time for the trajectory to reach the arm)
  waypoints: 4                 # IK waypoints per action along its screw motion, each timed within the limits
  settle_s: 0.05               # after the queued motion's end, the next action starts from the measured joints again
  max_tracking_error_rad: 0.002  # joint_states further than this from the plan (arm stopped, moved, reset): queue dropped;
                               # a motion from rest then waits (refused, 'waiting for the arm to settle') for joint_states
                               # stamped after the dropped motion's end + max_lag_s showing the arm at rest
  max_lag_s: 0.2               # joint_states on the planned path, moving as planned, up to this far behind (a late trajectory): plan shifted, not dropped
  history_s: 1.0               # how long past waypoints are kept to compare joint_states against
follow:                        # a controller that subscribes and executes nothing (stopped): told from joint_states
  timeout_s: 1.0               # joint_states this long after a trajectory asked the arm to move (their clock, and wall time),
                               # still where it stood: actions refused ('the arm does not follow the trajectories on ...'); 0 = never;
                               # must exceed queue start_lead_s + max_queue_s + max_lag_s (how late a motion sent may begin)
  tolerance_rad: 0.002         # a joint further than this from where the arm stood: it moved (and follows again)
  retry_s: 1.0                 # refused this long, then actions are sent again, the arm given timeout_s again to show it moves
  joint_states_timeout_s: 0.5  # no usable joint_states received for this long (this node's clock, and wall time): every action
                               # refused ('no joint_states arrive on ...': a motion from the last ones could jerk an arm moved since); 0 = never
  joint_states_agree_rad: 0.05 # two nodes publishing the arm's joint_states further apart than this on a joint (plus what it can move
                               # between them): every action refused ('two nodes publish ...') until the later one is silent 2 s; 0 = off
ik:
  max_iterations: 500
  restarts: 12
  restart_spread_rad: 1.0
  position_tolerance_m: 1.0e-5
  orientation_tolerance_rad: 1.0e-4
  random_seed: 0
