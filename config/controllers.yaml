# Gains and options of the four per-limb controllers (MODEL.md section 6).
# A ROS 2 parameter file: the controller node loads it with `--ros-args --params-file`, the
# offline tools read the same file (maryland_control.gains.load_controllers). Any subset of keys
# may be given (a tuned-gains file with only `llfc:` loads); the rest take these defaults.
# Units: the controllers work on the joint error in degrees and output volts.
# Floats are written as floats (1.0, not 1): ROS types them.
# [paper] = stated by the paper; [default] = chosen by MODEL.md where the paper is silent.
/**:
  ros__parameters:
    pid:
      kp: 0.15           # [paper] V/deg
      ki: 0.05           # [paper] V/(deg s)
      kd: 0.04           # [paper] V s/deg
    fopid:               # PI^lambda D^mu
      kp: 0.15           # [default] V/deg (the paper omits it)
      ki: 0.8114         # [paper] V/(deg s^lambda)
      kd: 0.0502         # [paper] V s^mu/deg
      lam: 0.5           # [paper] integral order lambda
      mu: 0.5            # [paper] derivative order mu
    fofp_fopid:          # fuzzy pre-compensator e* = e + ku F(k1 e, k2 D^sigma e), FOPID on e*
      k1: 0.538          # [paper] 1/deg
      k2: 0.156          # [paper] s^sigma/deg
      sigma: 0.486       # [paper] pre-compensator derivative order
      ku: 3.537          # [paper] deg
      lam: 0.236         # [paper] integral order lambda
      mu: 0.726          # [paper] derivative order mu
      kp: 0.223          # [paper] V/deg
      ki: 0.6385         # [paper] V/(deg s^lambda)
      kd: 0.0429         # [paper] V s^mu/deg
    llfc:                # u = ku F_LL(k1 x, k2 dx/dt), x = theta - theta_ref = -e
      k1: 0.654          # [paper] 1/deg
      k2: 0.075          # [paper] s/deg
      ku: 2.546          # [paper] V
    options:
      fractional:
        method: oustaloup      # [default] oustaloup | grunwald_letnikov
        omega_low: 0.001       # [default] Oustaloup band lower edge, rad/s
        omega_high: 1000.0     # [default] Oustaloup band upper edge, rad/s
        order: 5               # [default] Oustaloup N: 2N+1 zero/pole pairs
        gl_memory: 0           # [default] Grunwald-Letnikov memory: 0 = full (every sample since
                               # t = 0), N > 0 = short memory of the last N samples
        discretisation: tustin # [default] Oustaloup sections: tustin | matched (pole-zero)
      fuzzy:
        inference: mamdani     # [default] mamdani (min, min, max, centroid) | product
        grid_points: 1001      # [default] centroid grid over y in [-10, 10]
      bumpless_tau: 0.05       # [default] decay time of the bumpless-start offset, s
