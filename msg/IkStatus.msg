# ik_node's verdict on one ViewAction.
Header header                  # stamp of the decision; frame_id = base frame of the IK
uint32 step                    # step of the ViewAction it answers
string source                  # source of that ViewAction
bool success                   # false: the arm holds still
string reason                  # why it failed, or a note (e.g. "clamped to the speed limits")
bool clamped                   # the twist was scaled down to the speed limits
float64 position_error_m       # IK residual
float64 orientation_error_rad
float64 solve_time_s
float64 trajectory_duration_s  # time given to the joint motion
uint32 dropped                 # ViewActions this ik_node refused so far because its motion queue was full
