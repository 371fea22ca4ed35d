# A planned gait as it goes to the robot: published (transient local) on `planned_gait` together with
# its trajectory on `joint_trajectory`, so that the evaluation and the executor know its cycles.
std_msgs/Header header
string gait_id                       # "<sec>.<nanosec:09d>" of the trajectory's header.stamp
string robot
float64 body_length_m
float64[] cycle_start_s              # start of each executed cycle, s from the trajectory's time 0, plus its end (cycles + 1 values)
CycleDisplacement[] predicted        # the prediction for each executed cycle (gait or partner), body frame of that cycle's start
string gait_json                     # the Gait (and partner) as JSON
