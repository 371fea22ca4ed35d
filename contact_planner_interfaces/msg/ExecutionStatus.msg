# The driver's account of one joint trajectory, published on `execution_status` at every change.
uint8 ACCEPTED=0     # validated; the approach to its first point begins
uint8 REJECTED=1     # refused (see message); the robot holds where it is
uint8 STARTED=2      # the trajectory's time 0 was reached at start_stamp (after the approach)
uint8 FINISHED=3     # the last point was commanded
uint8 ABORTED=4      # ended early by a fault (safe state) or a replacement; see message
uint8 STOPPED=5      # ended early by a stop request (empty trajectory or ~/stop); ramped to hold
std_msgs/Header header
uint8 state
string trajectory_id                  # "<sec>.<nanosec:09d>" of the trajectory's header.stamp (= the plan's gait_id)
builtin_interfaces/Time start_stamp   # when time 0 of the trajectory was commanded (driver's clock)
float64 approach_s                    # duration of the approach segment inserted before the first point
float64 duration_s                    # duration of the trajectory itself
uint32 points
float64 tracking_error_rad            # max |goal - present| over the joints at the last feedback
string message
