# The fair study of the four controllers (`maryland study`; docs/study/README.md).
# A ROS 2 parameter file like the other config files (a plain mapping works too).
# Floats are written as floats (0.0, not 0). [default] = chosen here; see README "maryland study".
/**:
  ros__parameters:
    study:
      controllers: ["pid", "fopid", "fofp_fopid", "llfc"]
      # The rig profiles tuned on (config/profiles/NAME.yaml, or a file, laid over the rig file),
      # the first the main one: `lab` (encoder, velocity filter, delay, PWM, Coulomb friction),
      # the study's answer, and `ideal` (the paper's loop) beside it, so that the report shows
      # what the ideal loop gave each controller's rank. `maryland study --profile NAME` studies
      # that profile alone.
      profiles: ["lab", "ideal"]
      seeds: [1, 2, 3, 4, 5, 6, 7, 8, 9, 10]   # the main profile: one NSGA-II search per
                                               # controller and seed
      # The profiles after the first run the first this many seeds: the ideal profile 5
      # (seeds 1-5; 0 = every seed).
      other_profile_seeds: 5
      population: 50             # individuals per generation, the same for every controller
      generations: 50            # the same budget for every controller
      duration: 30.0             # s, length of each closed-loop run (the paper's run)
      # Objectives, all minimised (FIGURE:LIMB, the figures of maryland_sim.loop.metrics):
      # the limb-1 SSE [rad^2] and the limb-1 effort above the static holding voltage,
      # sum (u1 - u_hold,1(theta_ref))^2 [V^2]. Other efforts: "activity:1" = sum (du1)^2,
      # "effort:1" = the paper's sum u1^2 (swamped by gravity: README).
      objectives: ["sse_rad2:1", "effort_above_hold:1"]
      # Settling window [s]: the start of each run the tracking objective (the SSE) leaves out,
      # so that it measures tracking, not the start-up from rest (the droop until the loop takes
      # up the platform's weight is nearly all of a whole-run SSE). The effort counts the whole
      # run; the tables keep the whole-run SSE (the paper's figure) beside it. 0.0 = the paper's.
      settling: 1.0
      # Efforts reported beside the objectives for every chosen gain set.
      report_figures: ["sse_rad2", "effort", "effort_above_hold", "activity"]
      # Choice 1: the least SSE with the effort objective <= this budget [the effort
      # objective's unit]; 0.0 = the effort objective of the paper's-gains PID run.
      effort_budget: 0.0
      # Hypervolume reference point, one for all four controllers: the objectives are mapped to
      # (log10(SSE / SSE_pid), effort / effort_pid), PID at the paper's gains, and the point is
      # (log10(hv_reference[0]), hv_reference[1]): 10x the paper-PID SSE and 10x its effort.
      hv_reference: [10.0, 10.0]
      # The SSE axis of the hypervolume is floored at n q^2 / 12 [rad^2], the SSE of an encoder's
      # quantisation error of width q [rad] over the n steps measured, so that SSE decades no
      # sensor resolves count for nothing. q = 2 pi / (counts N) from the encoder of the profile
      # `floor_profile` (its rig.sensing.encoder_counts and rig.motor.N), and that one q floors
      # every profile's hypervolume (the ideal profile's too: decades the lab rig's sensor cannot
      # see count for nothing there either). The lab profile's 2000 counts/rev (500 lines x 4) on
      # the motor behind N = 20 give 1.5708e-4 rad at the joint.
      floor_profile: "lab"
      # floor_profile "" takes this q [rad] instead (a plain override; 0.0 = no floor).
      encoder_resolution: 0.0
      # Robustness of the chosen gains (the paper's second claim)
      disturbance_amplitudes: [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0]  # N m
      disturbance_frequency: 0.5   # Hz
      disturbance_limb: 1
      # Model-uncertainty Monte Carlo of the chosen gains on each profile's rig: the same draws
      # on every profile, each draw one rig (its sensing and PWM the profile's) run by every
      # gain set. Each factor is uniform in its range; the delay over the integers.
      monte_carlo:
        draws: 200               # model draws, each run by every chosen gain set
        seed: 2026               # fixed: the same draws (and bootstrap resamples) every time
        payload: 0.30            # m_p uniform in (1 +/- 0.30) x nominal
        resistance: 0.20         # motor R uniform in (1 +/- 0.20) x nominal
        torque_constant: 0.10    # K_t (and K_b, the same constant in SI units) (1 +/- 0.10)
        inductance: 0.20         # motor L (1 +/- 0.20) x nominal
        rotor_inertia: 0.20      # rotor J_m (1 +/- 0.20) x nominal
        friction_max: 0.5        # N m s/rad: joint friction b_theta uniform in [0, this]
        coulomb_max: 0.2         # N m: Coulomb friction F_c uniform in [0, this] (lab: 0.1)
        delay_min: 0             # samples: the command delay d uniform in delay_min..delay_max
        delay_max: 2
        # percentile bootstrap 95 % intervals on each gain set's SSE median and 95th
        # percentile over its stable draws (resamples drawn from `seed`)
        bootstrap_resamples: 2000
        draws_per_task: 20       # draws per task (a task is the unit that resumes); the tasks
                                 # group the draws by delay (the runner's delay is per batch)
      # Held-out validation: the chosen gains (and the paper's) on runs they were not tuned on.
      validation:
        speed_factor: 2.0          # the paper's moves twice as fast (the run half as long)
        sine_amplitude: [0.02, 0.02, 0.02]   # m, x y z about home
        sine_frequency: 1.0        # Hz, every axis
        # a path through home-relative waypoints [m] at fractions of the run
        waypoint_fractions: [0.0, 0.2, 0.4, 0.6, 0.8, 1.0]
        waypoint_x: [0.0, 0.03, 0.03, -0.03, -0.03, 0.0]
        waypoint_y: [0.0, 0.0, 0.03, 0.03, -0.03, 0.0]
        waypoint_z: [0.0, 0.02, 0.0, -0.02, 0.0, 0.0]
        payload_factor: 1.5        # the paper's run with the platform mass +50 %
      algorithm:                 # NSGA-II operators, as config/tuning.yaml
        crossover_prob: 0.9
        crossover_eta: 15.0
        mutation_prob: 0.9
        mutation_eta: 20.0
        mutation_prob_var: 0.0
      # Decision variables per controller, [lower, upper], wide enough that the bounds do not
      # decide the answer: what limits the gains is the closed loop. `python
      # scripts/gain_limits.py` raises one gain at a time on the paper's 30 s run: a PID's
      # tracking improves up to kp ~ 200 V/deg, kd ~ 1 V s/deg, ki ~ 1e4 V/(deg s) (with
      # kp 20) and the loop chatters between the supply rails (or oscillates, for ki) beyond;
      # an FOPID's ki oscillates from ~ 500 (with kp 17), an LLFC chatters from k1 ~ 50,
      # k2 ~ 0.5. Together the limits move (the study finds PIDs with kp 135, ki 1e5 that track),
      # so the ranges reach far beyond. The gains span decades: they are searched on a log scale
      # (`log_scale` below, lower bounds above 0); the fractional orders, within (0, 2), and
      # the LLFC's output scaling ku (volts: beyond the 24 V supply it only saturates) on a
      # linear one. The study warns of any chosen gain within 1 % of a bound (in log10 for a
      # log-scale gain) and says whether candidates near that bound were unstable.
      bounds:
        pid:
          kp: [0.01, 1000.0]
          ki: [0.01, 1000000.0]
          kd: [0.0001, 10.0]
        fopid:
          kp: [0.01, 1000.0]
          ki: [0.01, 1000000.0]
          kd: [0.0001, 10.0]
          lam: [0.05, 1.95]
          mu: [0.05, 1.95]
        fofp_fopid:
          k1: [0.01, 1000.0]
          k2: [0.001, 100.0]
          sigma: [0.05, 1.95]
          ku: [0.001, 100.0]
          lam: [0.05, 1.95]
          mu: [0.05, 1.95]
          kp: [0.01, 1000.0]
          ki: [0.01, 1000000.0]
          kd: [0.0001, 10.0]
        llfc:
          k1: [0.01, 1000.0]
          k2: [0.0001, 10.0]
          ku: [0.0, 48.0]
      log_scale:
        pid: ["kp", "ki", "kd"]
        fopid: ["kp", "ki", "kd"]
        fofp_fopid: ["k1", "k2", "ku", "kp", "ki", "kd"]
        llfc: ["k1", "k2"]
    # `maryland study --quick`: these values replace the ones above (a short end-to-end study).
    quick:
      seeds: [1, 2]
      other_profile_seeds: 1
      population: 8
      generations: 3
      duration: 2.0
      settling: 0.5
      disturbance_amplitudes: [0.0, 1.0]
      monte_carlo:
        draws: 6
        draws_per_task: 3
        bootstrap_resamples: 200
