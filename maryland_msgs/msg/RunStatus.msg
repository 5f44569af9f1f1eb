# How a run of the rig ended: simulator -> recorder (and anyone), on /run/status.
# Latched: reliable, transient-local, depth 1, so a late subscriber still gets it.
# The trajectory node, which computes the tracking errors, publishes state "unstable" when an
# error leaves run.error_bound_deg (or is not finite); the simulator then stops at that step and
# publishes the same verdict as the run's final status. Otherwise only the simulator publishes.

std_msgs/Header header   # stamp: sim time t_k of the step the run ended at; frame_id: "base"
string state             # completed | unstable | failed | interrupted
uint64 step              # the step the run ended at: steps 0 .. step-1 were integrated
uint8 limb               # the limb the verdict names (1, 2 or 3), 0 for none
string reason            # one line; for "unstable" the offline runner's CaseResult.failure text
