"""The shared table of bad parameter files: the offline loaders and the nodes reject each one
with the same one-line message (test/core/test_config.py and test/nodes/test_node_config.py run
the SAME list).

Each case: (id, file text, section whose loader/node reads it, words the message must hold).
`section` picks the offline loader (rig -> load_rig, run -> load_run, controllers ->
load_controllers) and the node (rig, run -> sim_node; controllers -> controller_node).
`rcl_parses`: rcl reads the file without complaint, so a node built in a context holding it
must reject it by itself (not only its main's check of the file).
"""

W = "/**:\n  ros__parameters:\n"        # every node's section


def params(body: str) -> str:
    """`body` (YAML lines of parameters, indented 4) under '/**: ros__parameters:'."""
    return W + "".join(f"    {line}\n" for line in body.splitlines())


# (id, text, section, words, rcl_parses)
CASES = [
    # -- the layout, as rcl reads it
    ("tabs", "/**:\n\tros__parameters:\n\t\trig: {gravity: 9.8}\n", "rig",
     ["not valid YAML", "found character '\\t' that cannot start any token", "line 2"], False),
    ("top-level list", "- rig\n- run\n", "rig",
     ["expected node sections at the top level, got a list"], False),
    ("cut short", W + "    rig: {gravity: 9.8\n", "rig", ["not valid YAML"], False),
    ("empty ros__parameters", W, "rig",
     ["/**.ros__parameters: expected a mapping of parameters, got None"], False),
    ("ros__parameters 5", "/**:\n  ros__parameters: 5\n", "run",
     ["/**.ros__parameters: expected a mapping of parameters, got 5"], False),
    ("plain mapping", "rig:\n  masses:\n    m_p: 0.7\n", "rig",
     ["rig/masses/m_p: a value outside any 'ros__parameters:' section"], False),
    ("beside ros__parameters", "/**:\n  ros__parameters: {lockstep: true}\n  params: 1\n", "rig",
     ["/**: 'params' beside 'ros__parameters'"], False),
    ("mixed list", params("rig: {home: [0.0, 0, 0.3]}"), "rig",
     ["rig.home: a list holds values of one type"], False),
    # -- files that say nothing: refused, never run on the defaults
    ("empty file", "", "rig", ["an empty file (nothing but blanks or comments)"], True),
    ("comment-only file", "# the rig\n# (nothing set)\n", "run",
     ["an empty file (nothing but blanks or comments)"], True),
    ("cut after the node name", "# the rig\n/**:\n", "controllers",
     ["/**: an empty section"], False),
    ("cut after a section", params("rig:\n  gravity: 9.8\n  masses:"), "rig",
     ["rig.masses: no value"], False),
    ("empty node section", "rig: {}\n", "rig", ["rig: an empty section"], True),
    ("empty wildcard section", "/**: {}\n", "run", ["/**: an empty section"], True),
    ("empty namespace section", "/rig1:\n  sim: {}\n", "rig", ["/rig1/sim: an empty section"],
     True),
    # rcl reads it, but rclpy's Node refuses the empty value (a ValueError) before a node's own
    # code runs: only the mains, which check the file first, can say it in one line
    ("empty parameter section", params("rig: {}"), "rig", ["rig: an empty section"], False),
    # -- paths the file system cannot take
    ("100 kB output path", params("output: " + "x" * 100_000), "run",
     ["output: a path of 100000 bytes, longer than PATH_MAX (4096 bytes)", "(100002 chars)"],
     True),
    ("over-long path component", params("output: results/" + "b" * 300), "run",
     ["output: a path component of 300 bytes, longer than NAME_MAX (255 bytes)"], True),
    # -- names no node knows
    ("misspelt key", params("rig: {masses: {m_pp: 5.0}}"), "rig",
     ["rig.masses.m_pp: unknown key; allowed keys of rig.masses are m_a, m_b, m_p"], True),
    ("misspelt section", params("rigg: {motor: {V_max: 6.0}}"), "rig",
     ["rigg: unknown top-level key; expected one of rig, run, pid"], True),
    ("misspelt gain", params("pid: {kpp: 0.3}"), "controllers",
     ["pid.kpp: unknown key; allowed keys of pid are kp, ki, kd"], True),
    ("misspelt node parameter", params("lockstepp: true"), "run",
     ["lockstepp: unknown top-level key"], True),
    ("parameter used as a section", params("lockstep: {value: true}"), "rig",
     ["lockstep.value: unknown key; lockstep is a node parameter, not a section"], True),
    # -- values
    ("integer for a float", params("rig: {masses: {m_p: 1}}"), "rig",
     ["rig.masses.m_p: expected a float in [1e-06, 1000.0] (kg), got 1 (write 1.0, not 1)"],
     True),
    ("negative mass", params("rig: {masses: {m_p: -0.5}}"), "rig",
     ["rig.masses.m_p: -0.5 is outside the allowed range"], True),
    ("negative frequency", params("run: {reference: {sine_frequency: [-5.0, 0.2, 0.2]}}"), "run",
     ["run.reference.sine_frequency: -5.0 is outside the allowed range; expected 3 floats "
      "(x, y, z) in [0.0, 100.0] (Hz)"], True),
    ("megahertz frequency", params("run: {reference: {sine_frequency: [1.0e+6, 0.2, 0.2]}}"),
     "run", ["run.reference.sine_frequency: 1000000.0 is outside the allowed range"], True),
    ("two-element home", params("rig: {home: [0.0, 0.0]}"), "rig",
     ["rig.home: expected 3 floats (x, y, z) in [-10.0, 10.0] (m), got 2"], True),
    ("gl_memory beyond the machine", params("options: {fractional: {gl_memory: 1000000}}"),
     "controllers", ["options.fractional.gl_memory: 1000000 is outside the allowed range; "
                     "expected an int in [0, 100000] (samples)"], True),
    ("unknown controller", "limb1_controller:\n  ros__parameters:\n    controller_type: mpc\n",
     "controllers", ["controller_type: expected one of 'pid', 'fopid', 'fofp_fopid', 'llfc', "
                     "got 'mpc'"], True),
    ("100 kB value", params("controller_type: " + "x" * 100_000), "controllers",
     ["controller_type: expected one of", "(100002 chars)"], True),
    ("negative encoder counts", params("rig: {sensing: {encoder_counts: -2000}}"), "rig",
     ["rig.sensing.encoder_counts: -2000 is outside the allowed range; expected an int in "
      "[0, 1000000000] (counts/rev)"], True),
    ("delay beyond 10 samples", params("rig: {actuation: {delay: 11}}"), "rig",
     ["rig.actuation.delay: 11 is outside the allowed range; expected an int in [0, 10] "
      "(samples)"], True),
    ("negative PWM bits", params("rig: {actuation: {pwm_bits: -1}}"), "rig",
     ["rig.actuation.pwm_bits: -1 is outside the allowed range; expected an int in [0, 32] "
      "(bits)"], True),
    ("negative angle noise", params("rig: {sensing: {angle_noise: -1.0e-4}}"), "rig",
     ["rig.sensing.angle_noise: -0.0001 is outside the allowed range"], True),
    ("zero Coulomb velocity scale", params("rig: {friction: {velocity_scale: 0.0}}"), "rig",
     ["rig.friction.velocity_scale: 0.0 is outside the allowed range"], True),
    # -- cross-field checks
    ("velocity cut-off above Nyquist", params("rig: {sensing: {velocity_cutoff: 600.0}}"),
     "rig", ["rig.sensing.velocity_cutoff: 600 Hz is above the Nyquist frequency 1/(2 T) = "
             "500 Hz of run.period = 0.001 s; expected 0.0 (off) or a cut-off in (0, 500] Hz"],
     True),
    ("cut-off above the Nyquist of a slower run",
     params("rig: {sensing: {velocity_cutoff: 150.0}}\nrun: {period: 0.005}"), "run",
     ["rig.sensing.velocity_cutoff: 150 Hz is above the Nyquist frequency 1/(2 T) = 100 Hz"],
     True),
    ("rod too short", params("rig: {geometry: {l2: 0.05}, home: [0.0, 0.1, 0.3]}"), "rig",
     ["rig.geometry.l2: 0.05 m is too short to assemble limb"], True),
    ("cannot reach", params("rig: {geometry: {l1: 0.01}}"), "rig",
     ["rig.geometry: limb 1 cannot reach the home pose"], True),
    ("run shorter than a period", params("run: {duration: 0.0001}"), "run",
     ["run.duration: 0.0001 s is shorter than one period"], True),
    ("Oustaloup band upside down", params("options: {fractional: {omega_low: 5.0e+3}}"),
     "controllers", ["options.fractional.omega_high: 1000.0 rad/s must exceed omega_low"], True),
]

#: A message is one line and never echoes a long value in full.
MAX_MESSAGE = 600
