"""The registry of the rig's controllers: one entry per controller, every list derived from it.

An entry joins what the configuration declares of a controller (its name on its gains class,
`maryland_control.gains`) with its kernel (the kind code the compiled kernels dispatch on) and
its ros2_control-style class. The order is the kind order: pid, fopid, fofp_fopid, llfc. How
plots and tables show a controller is theirs (`maryland_sim.bags.plot_style`).
"""

from __future__ import annotations

from dataclasses import dataclass

from maryland_control.controllers import CONTROLLERS, Controller


@dataclass(frozen=True)
class ControllerSpec:
    """One controller of the rig."""

    name: str                  # registry name: parameter section and controller_type value
    gains: type                # its gains dataclass
    kind: int                  # the kernels' kind code
    controller: type[Controller]


REGISTRY: dict[str, ControllerSpec] = {
    name: ControllerSpec(name, cls.GAINS, cls.KIND, cls)
    for name, cls in CONTROLLERS.items()}
#: The controller names, in kind order.
NAMES: tuple[str, ...] = tuple(REGISTRY)


def controller_spec(name: str) -> ControllerSpec:
    """The entry of controller `name`; ValueError naming the allowed names otherwise."""
    if name not in REGISTRY:
        raise ValueError(f"{name!r} is not a controller; allowed: {', '.join(NAMES)}")
    return REGISTRY[name]

