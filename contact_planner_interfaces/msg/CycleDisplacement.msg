# Displacement of the robot over one gait cycle, measured (motion capture) or simulated,
# with the planner's prediction beside it.
# Frame: the body frame at the start of the cycle (x forward, y left, z up, theta counter-clockwise
# about z: REP-103), origin at the geometric centre; header.frame_id is FRAME_ID.
# Lengths in body lengths (BL): metres = BL x GaitPlan.body_length_m (the hexapod's 0.3 m); angles in rad.
string FRAME_ID=cycle_start          # header.frame_id: the body frame at start_stamp (not a tf frame)
std_msgs/Header header
string gait_id                       # gait_id of the plan (PlanGait / ExecuteGait)
uint32 cycle_index                   # 0-based cycle of the executed trajectory
builtin_interfaces/Time start_stamp  # start of the cycle (driver's clock)
builtin_interfaces/Time end_stamp    # end of the cycle
float64 dx_bl                        # forward, BL (x body_length_m for metres)
float64 dy_bl                        # left, BL (x body_length_m for metres)
float64 dtheta_rad                   # counter-clockwise, rad
float64 predicted_dx_bl              # the planner's prediction for this cycle, BL (NaN when unknown)
float64 predicted_dy_bl              # BL
float64 predicted_dtheta_rad         # rad
bool valid                           # false: the values are not a measurement of this cycle (see reason)
string reason                        # why not valid (mocap gap, NaN pose, jump, out-of-order stamps, ...)
float64 max_tilt_rad                 # measured: largest tilt of the body's up axis from the vertical (NaN: unknown)
bool tipped                          # measured: the body tilted past the evaluation's max_tilt_deg in the cycle
