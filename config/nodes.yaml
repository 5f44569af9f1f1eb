# The nodes' own parameters (beyond rig.yaml, run.yaml and controllers.yaml), one section per
# node name, as ROS 2 parameter files do. Load it with the others:
#   rig --ros-args --params-file config/rig.yaml --params-file config/run.yaml \
#       --params-file config/controllers.yaml --params-file config/nodes.yaml
# The values here are the defaults; a recording run sets wait_for_subscribers: 2 and
# sync_every: 250 (rig does so by itself when it records).
sim:
  ros__parameters:
    lockstep: true            # false: free-running on a wall-clock timer
    startup_timeout: 60.0     # s: step 0 waits this long for the graph to appear
    command_timeout: 5.0      # s: a step without a limb's command this long stops the run
    resend_period: 0.25       # s: re-publish the current step while waiting
    sync_every: 0             # steps: wait for the recorder's acknowledgements (0: never)
    exit_when_done: true
    wait_for_graph: true
    wait_for_subscribers: 1   # /joint_states subscriptions to wait for before step 0
trajectory:
  ros__parameters:
    lockstep: true
    wait_for_subscribers: 1
limb1_controller:
  ros__parameters:
    limb: 1
    controller_type: llfc     # pid | fopid | fofp_fopid | llfc
    lockstep: true
    wait_for_subscribers: 1
limb2_controller:
  ros__parameters:
    limb: 2
    controller_type: llfc
    lockstep: true
    wait_for_subscribers: 1
limb3_controller:
  ros__parameters:
    limb: 3
    controller_type: llfc
    lockstep: true
    wait_for_subscribers: 1
recorder:
  ros__parameters:
    output: ""                # bag folder; empty: results/bags/rig_<date>_<time>
    storage: mcap             # mcap | sqlite3
    qos_depth: 100000         # messages per topic it may fall behind before one is lost
    flush_period: 1.0         # s
