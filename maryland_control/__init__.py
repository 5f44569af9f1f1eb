"""Controller core of the Maryland rig (no rclpy): PID, FOPID, FOFP-FOPID and LLFC.

Errors go in as SI (rad, rad/s), are handled in degrees inside (MODEL.md section 6) and the
output is a voltage saturated to +/- v_max.  `controllers` holds the compiled kernels and the
ros2_control-style classes, `gains` the typed gains and options (their schema), `fractional`
the D^r operators, `fuzzy` the inference surfaces, `schema` the declaration engine and
`kernel_cache` numba's cache folder.  It imports nothing of `maryland_sim`: it is the bottom
layer the simulator builds on (reading `config/controllers.yaml` is
`maryland_sim.base.config.load_controllers`'s).
"""

from . import kernel_cache  # noqa: F401  (before any kernel is compiled)
from .controllers import (
    CONTROLLERS,
    FOFP_FOPID,
    FOPID,
    KIND_NAMES,
    LLFC,
    PID,
    Controller,
    FOFPFOPIDController,
    FOPIDController,
    LLFCController,
    PIDController,
    controller_activate,
    controller_reset,
    controller_update,
    kernel_inputs,
    kind_code,
    make_controller,
    state_size,
)
from .gains import (
    ControllerOptions,
    ControllersConfig,
    FOFPFOPIDGains,
    FOPIDGains,
    FractionalOptions,
    FuzzyOptions,
    LLFCGains,
    PIDGains,
    build_controllers,
    from_parameters,
    gains_yaml,
    parameter_table,
)

__all__ = [
    "CONTROLLERS", "KIND_NAMES", "PID", "FOPID", "FOFP_FOPID", "LLFC", "Controller",
    "PIDController", "FOPIDController", "FOFPFOPIDController", "LLFCController",
    "controller_update", "controller_reset", "controller_activate", "kernel_inputs", "kind_code",
    "make_controller", "state_size", "ControllerOptions", "ControllersConfig", "PIDGains",
    "FOPIDGains", "FOFPFOPIDGains", "LLFCGains", "FractionalOptions", "FuzzyOptions",
    "build_controllers", "parameter_table", "from_parameters", "gains_yaml",
]
