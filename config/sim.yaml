# sim_node parameters (loaded into ~ by launch/sim.launch). Units in the names.
camera_rate_hz: 10.0        # colour + depth + visibility, per simulated second
joint_state_rate_hz: 50.0
real_time_factor: 1.0       # pace simulated time to the wall clock; 0 = as fast as possible
physics_dt_s: 0.01
world_frame: world
camera_frame: camera_color_optical_frame
target_frame: target_fruit
# Scene at start-up; change it later with the sim/reset service.
seed: 1000000               # test split starts at 1000000
crop: pepper
occlusion: medium
viewpoint: 0                # -1 = the arm's home pose
density: 0                  # 0 = viewpoints.density
disturbance: none           # plants that move: none, sway, offset or sway+offset (every scene; seeded)
home_joints: [-0.6328, -1.9176, 2.3161, -0.2988, 0.9403, -1.6297]
camera:
  width: 640
  height: 480
  vfov_deg: 42.0            # square pixels: 54.9 x 42 deg at 640x480, 69.4 x 42 deg at 848x480
  policy_width: 128
  policy_height: 96
  near_m: 0.05
  far_m: 3.0
  min_depth_m: 0.1
  max_depth_m: 3.0
  depth_noise_std_m: 0.0
  rgb_noise_std: 0.0
  shadows: true
visibility:                 # the definition of an ideal view
  min_visible_fraction: 0.95
  margin_frac: 0.02
  min_distance_m: 0.15
  max_distance_m: 0.60
  width: 160
  height: 120
viewpoints:
  density: 50
  test_density: 72
  cap_half_angle_deg: 50.0
  cap_elevation_deg: 10.0
  min_radius_m: 0.26
  max_radius_m: 0.36
  max_visible_fraction: 0.6
  max_solution_angle_deg: 60.0  # an ideal probe view lies within this angle of every initial viewpoint
