# One camera motion command from a view planner (ACT, expert, teleop, rvp, random).
# The twist is a constant camera velocity expressed in header.frame_id (the camera's optical
# frame by default: z forward, x right, y down), held for `duration` seconds. At 10 Hz the
# planner sends duration = 0.1; the displacement is exp(duration * twist) on SE(3).
Header header              # stamp; frame_id = the camera frame the motion is expressed in
geometry_msgs/Twist twist  # camera velocity in that frame: m/s and rad/s
float64 duration           # seconds to apply it (0.1 at 10 Hz)
uint32 step                # step within the episode (0 = first command)
string source              # act, expert, teleop, rvp, random
