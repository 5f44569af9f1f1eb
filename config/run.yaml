# One closed-loop run (MODEL.md sections 5, 8, 10). A ROS 2 parameter file like rig.yaml.
/**:
  ros__parameters:
    run:
      period: 0.001        # [default] control period T, s
      substeps: 2          # [default] RK4 sub-steps per period
      duration: 30.0       # [paper] three 10 s moves
      error_bound_deg: 20.0  # [default] |e| beyond this marks the run unstable, deg
      disturbance:         # [paper] sinusoidal torque on limb 1; amplitude 0 = nominal
        amplitude: 0.0     # N m (the paper sweeps 0.1 .. 1.0)
        frequency: 0.5     # [default] Hz
        limb: 1
      reference:
        kind: paper        # paper | hold | sinusoid | waypoints
        amplitude: 0.04    # [default] m, each out-and-back move
        segment_duration: 10.0  # [default] s per move
