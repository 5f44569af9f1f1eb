# The simulated Maryland manipulator rig (MODEL.md sections 1-4).
# A ROS 2 parameter file: the nodes load it with `--ros-args --params-file config/rig.yaml`, the
# offline tools read the same file. Floats are written as floats (0.0, not 0): ROS types them.
# [paper] = stated by the paper; [default] = chosen by MODEL.md where the paper is silent.
/**:
  ros__parameters:
    rig:
      geometry:
        a: 0.15          # [default] base radius, m
        b: 0.05          # [default] platform radius, m
        l1: 0.20         # [default] input link, m
        l2: 0.35         # [default] parallelogram rod, m
      masses:
        m_a: 0.20        # [default] input link, kg
        m_b: 0.10        # [default] each parallelogram rod, kg (half at each end [paper])
        m_p: 0.50        # [default] platform, kg
      motor:             # PMDC motor per limb [paper: model; default: values]
        R: 1.0           # armature resistance, ohm
        L: 0.001         # armature inductance, H (L/R equals the 1 ms period)
        Kt: 0.05         # torque constant, N m/A
        Kb: 0.05         # back-emf constant, V s/rad
        Jm: 1.0e-05      # rotor inertia, kg m^2
        Bm: 1.0e-05      # rotor viscous friction, N m s/rad
        N: 20.0          # gear ratio
        V_max: 24.0      # supply / saturation, V
      gravity: 9.81      # m/s^2 along -z
      joint_friction: 0.0  # [default] extra joint viscous friction b_theta, N m s/rad
      home: [0.0, 0.0, 0.30]  # [default] home pose M0, m
      # The lab rig's non-ideal effects (MODEL.md, "The lab rig"), all off here: the ideal loop.
      # A profile in config/profiles/ (`--profile lab`) lays its values over these.
      friction:
        coulomb: 0.0           # Coulomb torque F_c at each joint, N m (0: none)
        velocity_scale: 0.001  # tanh(thetadot / v_s) velocity scale v_s, rad/s
      sensing:
        encoder_counts: 0      # counts per motor revolution after quadrature (0: exact angle)
        angle_noise: 0.0       # white Gaussian angle noise, rad (0: none)
        velocity_cutoff: 0.0   # low-pass on the backward difference, Hz (0: true velocity)
      actuation:
        delay: 0               # samples from a measurement to its command at the motor
        pwm_bits: 0            # PWM / DAC resolution over +/- V_max (0: real-valued voltage)
