# Motor command of one limb at one control step: controller i -> sim_node.
# The simulator holds it over [t_k, t_k+1] (zero-order hold).

std_msgs/Header header    # stamp: sim time t_k of the error this answers; frame_id: "limb<i>"
uint64 step               # control step index k, copied from the LimbError it answers
uint8 limb                # 1, 2 or 3

float64 voltage           # armature voltage, already saturated to +/- v_max [V]
bool saturated            # true when the controller's raw output was clipped
string controller_type    # controller that produced this command: pid | fopid | fofp_fopid | llfc
uint32 controller_epoch   # 0 at start, +1 at every applied controller switch (segment id)
