# How a run of the rig goes and how it ended: simulator -> recorder (and anyone), on /run/status.
# Latched: reliable, transient-local, depth 1, so a late subscriber still gets it.
# When step 0 goes out the simulator latches "running"; its final status replaces it. Only the
# four final states end a run: a node waiting for the end takes "running" for "not ended".
# The trajectory node, which computes the tracking errors, publishes state "unstable" when an
# error leaves run.error_bound_deg (or is not finite); the simulator then stops at that step and
# publishes the same verdict as the run's final status. Otherwise only the simulator publishes.
#
# state: running     - the run goes on (step 0 went out; step: 0, reason: its length)
#        completed   - every step of the run was taken
#        unstable    - the error bound was exceeded or the plant failed (the runner's "unstable")
#        failed      - a node of the graph failed (a silent controller, a bad command, no graph)
#        interrupted - stopped by a signal (Ctrl-C, SIGTERM) or a RunExperiment goal's cancel

std_msgs/Header header   # stamp: sim time t_k of the step the run ended at; frame_id: "base"
string state             # running | completed | unstable | failed | interrupted
uint64 step              # the step the run ended at: steps 0 .. step-1 were integrated
                         # (running: the step it started at, 0)
uint8 limb               # the limb the verdict names (1, 2 or 3), 0 for none
string reason            # one line; for an exceeded error bound the runner's CaseResult.failure
