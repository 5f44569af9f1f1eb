"""Controller core of the Maryland rig (no rclpy): PID, FOPID, FOFP-FOPID and LLFC.

Errors go in as SI (rad, rad/s), are handled in degrees inside (MODEL.md section 6) and the
output is a voltage saturated to +/- v_max.  `controllers` holds the compiled kernels and the
ros2_control-style classes, `gains` the typed configuration (`config/controllers.yaml`),
`fractional` the D^r operators and `fuzzy` the inference surfaces.
"""

from maryland_sim.base import kernel_cache  # noqa: F401  (before any kernel is compiled)

from .controllers import (CONTROLLERS, FOFP_FOPID, FOPID, KIND_NAMES, LLFC, PID, Controller,
                          FOFPFOPIDController, FOPIDController, LLFCController, PIDController,
                          controller_activate, controller_reset, controller_update, kernel_inputs,
                          kind_code, make_controller, state_size)
from .gains import (ControllerOptions, ControllersConfig, FOFPFOPIDGains, FOPIDGains,
                    FractionalOptions, FuzzyOptions, LLFCGains, PIDGains, from_parameters,
                    gains_yaml, load_controllers, parameter_table)

__all__ = [
    "CONTROLLERS", "KIND_NAMES", "PID", "FOPID", "FOFP_FOPID", "LLFC", "Controller",
    "PIDController", "FOPIDController", "FOFPFOPIDController", "LLFCController",
    "controller_update", "controller_reset", "controller_activate", "kernel_inputs", "kind_code",
    "make_controller", "state_size", "ControllerOptions", "ControllersConfig", "PIDGains",
    "FOPIDGains", "FOFPFOPIDGains", "LLFCGains", "FractionalOptions", "FuzzyOptions",
    "load_controllers", "parameter_table", "from_parameters", "gains_yaml",
]
