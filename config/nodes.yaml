# The nodes' own parameters (beyond rig.yaml, run.yaml and controllers.yaml), one section per
# node name in any namespace, as ROS 2 parameter files do. Written from maryland_sim/base/node_config.py
# (the one place the defaults live; test_node_config checks this file against it).
# Load it with the others:
#   rig --ros-args --params-file config/rig.yaml --params-file config/run.yaml \
#       --params-file config/controllers.yaml --params-file config/nodes.yaml
# Left out: wait_for_subscribers and sync_every, whose defaults depend on whether the rig
# records (1 and 0; 2 and 250 with a recorder). A value set here or with -p wins over
# either default.
/**/sim:
  ros__parameters:
    lockstep: true
    startup_timeout: 60.0
    command_timeout: 5.0
    resend_period: 0.25
    exit_when_done: true
    wait_for_graph: true
    fresh_warning: 0.99
/**/trajectory:
  ros__parameters:
    lockstep: true
    target_duration: 2.0
/**/limb1_controller:
  ros__parameters:
    limb: 1
    controller_type: llfc
    lockstep: true
    min_swap_interval: 0.01
/**/limb2_controller:
  ros__parameters:
    limb: 2
    controller_type: llfc
    lockstep: true
    min_swap_interval: 0.01
/**/limb3_controller:
  ros__parameters:
    limb: 3
    controller_type: llfc
    lockstep: true
    min_swap_interval: 0.01
/**/recorder:
  ros__parameters:
    output: ''
    storage: mcap
    topics:
    - clock
    - joint_states
    - sim/true_joint_states
    - platform/position
    - platform/reference
    - limb1/error
    - limb2/error
    - limb3/error
    - limb1/command
    - limb2/command
    - limb3/command
    - run/status
    - run/applied_commands
    - rig/markers
    - reference/joint_trajectory
    - reference/platform_target
    - reference/platform_path
    - /tf
    - /tf_static
    - robot_description
    qos_depth: 100000
    flush_period: 1.0
    exit_when_done: true
/**/markers:
  ros__parameters:
    publish_period: 0.03333333333333333
    wait_for_viewers: 0
    parent_frame: world
    base_translation:
    - 0.0
    - 0.0
    - 0.0
    frame_prefix: ''
    exit_when_done: true
/**/rig:
  ros__parameters:
    record: false
    limbs:
    - 1
    - 2
    - 3
    serve: false
