# Tracking error of one actuated joint at one control step: trajectory_node -> controller i.
# SI units (REP-103). The controller converts to degrees internally (MODEL.md section 6).

std_msgs/Header header   # stamp: sim time t_k = step * period; frame_id: "limb<i>"
uint64 step              # control step index k; the command answering this error carries the same k
uint8 limb               # 1, 2 or 3

float64 error            # e = theta_ref - theta [rad]
float64 error_rate       # de/dt = thetadot_ref - thetadot [rad/s]
float64 reference        # theta_ref [rad]
float64 reference_rate   # thetadot_ref [rad/s]
float64 position         # theta, measured actuated joint angle [rad]
float64 velocity         # thetadot, measured actuated joint rate [rad/s]
