# A lab rig: what makes a real rig hard, with typical values (MODEL.md, "The lab rig", gives the
# sources; every value here is a default chosen by MODEL.md, not a measured rig).
# Laid over the rig file: `maryland simulate --profile lab`, or a further --params-file of the
# nodes (launch argument profile:=lab).
/**:
  ros__parameters:
    rig:
      friction:
        coulomb: 0.1           # N m at each joint
        velocity_scale: 0.001  # rad/s
      sensing:
        encoder_counts: 2000   # 500 lines x 4 (quadrature) on the motor: 1.57e-4 rad at the joint
        angle_noise: 0.0       # rad: the encoder's quantisation is the measurement error
        velocity_cutoff: 150.0 # Hz, below the 500 Hz Nyquist frequency of T = 1 ms
      actuation:
        delay: 1               # one sample of computation and transport
        pwm_bits: 12           # 12-bit PWM over +/- V_max: 5.9 mV steps at 24 V
