# NSGA-II tuning of the controllers' gains (MODEL.md section 7), read by `maryland tune`.
# A ROS 2 parameter file like the other config files (a plain mapping works too).
# Floats are written as floats (0.0, not 0). Every value here can be overridden on the command
# line (--population, --generations, --evaluations, --wall-time, --seed, --objective).
# [paper] = stated by the paper; [default] = chosen here where the paper is silent.
/**:
  ros__parameters:
    tuning:
      population: 50        # [default] individuals per generation
      # Termination: the search stops at the end of the first generation that reaches any
      # limit below; 0 switches a limit off. Command-line limits replace these three.
      generations: 50       # [default]
      evaluations: 0        # [default] closed-loop runs in all (0: no limit)
      wall_time: 0.0        # [default] seconds (0.0: no limit)
      seed: 1               # [default] same seed -> same front, whatever the workers
      # Objectives, all minimised: FIGURE:LIMB, FIGURE one of sse_rad2, sse_deg2, iae, itae,
      # rms, max_abs, effort, effort_above_hold, activity, saturated_time
      # (maryland_sim.loop.metrics.Figures), LIMB 1, 2, 3 or
      # "all" (sum over the three limbs). [paper] w1 = sum e11^2 (limb-1 SSE, rad^2) and
      # w2 = sum u1^2 (limb-1 effort, V^2) over the whole run.
      objectives: ["sse_rad2:1", "effort:1"]
      # Settling window [s]: the start of each run the tracking objectives (sse_rad2, sse_deg2,
      # iae, itae, rms) leave out; efforts count the whole run. 0.0 = the whole run [paper].
      settling: 0.0
      algorithm:            # NSGA-II operators as the paper lists them; values [default]
        crossover_prob: 0.9      # SBX: probability that a pair of parents is crossed
        crossover_eta: 15.0      # SBX distribution index
        mutation_prob: 0.9       # polynomial mutation: probability that an offspring mutates
        mutation_eta: 20.0       # polynomial mutation distribution index
        mutation_prob_var: 0.0   # per-variable probability; 0.0 = 1 / number of variables
      # Decision variables: per controller, the gains to tune with [lower, upper]. A gain not
      # listed keeps its value from --controllers / --gains. Gains act on the error in degrees
      # (MODEL.md section 6): V/deg, V/(deg s^lam), V s^mu/deg.
      bounds:
        llfc:               # [paper: the variables] [default: the bounds, MODEL.md section 7]
          k1: [0.0, 1.0]
          k2: [0.0, 1.0]
          ku: [0.0, 5.0]
        pid:                # [default] around the paper's 0.15 / 0.05 / 0.04
          kp: [0.0, 1.0]
          ki: [0.0, 1.0]
          kd: [0.0, 0.2]
        fopid:              # [default] around the paper's 0.15 / 0.8114 / 0.0502, lam = mu = 0.5
          kp: [0.0, 1.0]
          ki: [0.0, 2.0]
          kd: [0.0, 0.2]
          lam: [0.05, 1.0]
          mu: [0.05, 1.0]
        fofp_fopid:         # [default] around the paper's gains (MODEL.md section 6)
          k1: [0.0, 1.0]
          k2: [0.0, 1.0]
          sigma: [0.05, 1.0]
          ku: [0.0, 5.0]
          lam: [0.05, 1.0]
          mu: [0.05, 1.0]
          kp: [0.0, 1.0]
          ki: [0.0, 2.0]
          kd: [0.0, 0.2]
