# What the simulator applied to the three motors over one control period [t_k, t_k+1]:
# simulator -> recorder (and anyone), on run/applied_commands, one message per integrated step
# while something subscribes. The bag's record of whose command drove the plant: a command
# topic can have more than one publisher (a mistaken or hostile peer on the same domain), and
# the analysis splits the figures by the publisher whose command was applied.
# Reliable, volatile, keep-last, as the rig's other per-step topics.

uint8 SOURCE_COMMAND = 0    # the command answering step k
uint8 SOURCE_HELD = 1       # free-running: no command of step k in time; an older one held
uint8 SOURCE_FALLBACK = 2   # free-running: no command within command_timeout; 0 V

std_msgs/Header header      # stamp: sim time t_k; frame_id: "base"
uint64 step                 # control step k: the period [t_k, t_k+1] integrated
float64[3] voltage          # armature voltage applied to limbs 1, 2, 3 [V], clipped to +/- V_max
bool[3] clipped             # the command was beyond +/- V_max and was applied clipped
uint8[3] source             # SOURCE_COMMAND | SOURCE_HELD | SOURCE_FALLBACK, per limb
uint64[3] command_step      # the step the applied command answers (k, or older when held)
string[3] publisher         # fully qualified name of the node that published the applied
                            # command ("" for the 0 V fallback; "?" if it left the graph unnamed)
