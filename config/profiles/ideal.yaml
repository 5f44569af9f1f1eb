# The ideal loop: every non-ideal effect off (the values of config/rig.yaml), the paper's rig.
# A profile is laid over the rig file: `maryland simulate --profile ideal`, or a further
# --params-file of the nodes (launch argument profile:=ideal).
/**:
  ros__parameters:
    rig:
      friction:
        coulomb: 0.0
      sensing:
        encoder_counts: 0
        angle_noise: 0.0
        velocity_cutoff: 0.0
      actuation:
        delay: 0
        pwm_bits: 0
