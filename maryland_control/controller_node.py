"""controller_node: one limb's controller, swappable live with `ros2 param set`.

Subscribes /limb{i}/error and publishes /limb{i}/command for the same step. `controller_type`
(pid | fopid | fofp_fopid | llfc) and every gain are parameters. A change is validated in the
on-set callback (a rejected request changes nothing and says what is allowed), queued, and
applied at the next step boundary, atomically: the new controller is activated bumplessly from
the last command before it computes that step. The switch, the update and the saturation flag
are the offline runner's own kernels (`maryland_sim.loop.step`, through `LimbLoop`). Every
command names the controller that made it and the switch epoch, so a bag shows where each switch
happened.

A repeated step (the simulator re-publishes a step it has no commands for yet) is answered with
the command already computed for it; the controller's state advances once per step. A non-finite
error is never fed to the controller nor answered: the simulator then stops naming this limb.
"""

from __future__ import annotations

import math
import sys

import rclpy
from maryland_msgs.msg import LimbCommand, LimbError
from rcl_interfaces.msg import SetParametersResult
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions

from maryland_control.controllers import CONTROLLERS, gains_vector
from maryland_control.gains import ControllersConfig, from_parameters, parameter_table
from maryland_sim.base import topics
from maryland_sim.base.config import ConfigError, Motor, Run
from maryland_sim.loop.step import LimbLoop
from maryland_sim.ros.parameters import declare_table, read_table
from maryland_sim.ros.qos import LOCKSTEP_PARAMETER, lean_publisher_events, lean_subscription_events, lockstep_qos
from maryland_sim.ros.spinning import StopSignal, spin_node

NODE_PARAMETERS = {
    "limb": (1, {"description": "the limb this controller drives", "low": 1, "high": 3}),
    "controller_type": ("llfc", {"description": "controller in use",
                                 "choices": tuple(CONTROLLERS)}),
    "run.period": (Run().period, {"description": "control period T (must match the simulator)",
                                  "unit": "s", "low": 1e-6, "high": 1.0}),
    "wait_for_subscribers": (1, {"description": "matched subscriptions of the command topic to "
                                                "wait for before a step is answered (the "
                                                "simulator re-publishes it); 2 with a recorder",
                                 "low": 0, "high": 100}),
    "rig.motor.V_max": (Motor().V_max, {"description": "supply voltage: commands saturate at "
                                                       "+/- V_max", "unit": "V",
                                        "low": 1e-3, "high": 1e4}),
}
NODE_PARAMETERS.update(LOCKSTEP_PARAMETER)
READ_ONLY = ("limb", "run.period", "rig.motor.V_max", "wait_for_subscribers", "lockstep")
RUNTIME_SECTIONS = "pid.*, fopid.*, fofp_fopid.*, llfc.*, options.*"


class ControllerNode(Node):
    """A decentralised per-limb controller: its limb's error in, its motor voltage out."""

    def __init__(self, limb: int | None = None, **kwargs):
        overrides = list(kwargs.pop("parameter_overrides", []))
        overrides.insert(0, Parameter("use_sim_time", value=True))
        if limb is not None:
            overrides.append(Parameter("limb", value=int(limb)))
        name = kwargs.pop("node_name", None) or (f"limb{limb}_controller" if limb else
                                                 "limb_controller")
        super().__init__(name, parameter_overrides=overrides, **kwargs)
        for key, (default, meta) in NODE_PARAMETERS.items():
            declare_table(self, {key: (default, meta)}, read_only=key in READ_ONLY)
        self.gain_table = parameter_table()
        declare_table(self, self.gain_table)
        values = read_table(self, NODE_PARAMETERS)
        self.limb = int(values["limb"])
        self.period = float(values["run.period"])
        self.v_max = float(values["rig.motor.V_max"])
        self.wait_for_subscribers = int(values["wait_for_subscribers"])
        self.lockstep = bool(values["lockstep"])
        self.ready = self.wait_for_subscribers == 0
        ctype = values["controller_type"]
        if ctype not in CONTROLLERS:
            raise ConfigError(f"controller_type: {ctype!r} is not a controller; allowed: "
                              + ", ".join(CONTROLLERS))
        self.config: ControllersConfig = from_parameters(read_table(self, self.gain_table))
        self.controller_type = ctype
        self.controller = LimbLoop(ctype, self._gains(ctype, self.config), self.period,
                                   self.v_max)
        self.epoch = 0
        self.pending: tuple[str, ControllersConfig] | None = None
        self.last_step = -1
        self.last_msg: LimbCommand | None = None
        self.switch_steps: list[int] = []

        self.add_on_set_parameters_callback(self._validate)
        self.add_post_set_parameters_callback(self._queue)
        self.command_msg = LimbCommand(limb=self.limb)
        self.command_msg.header.frame_id = f"limb{self.limb}"
        self.command_pub = self.create_publisher(LimbCommand, topics.limb_command(self.limb),
                                                 lockstep_qos(self.lockstep),
                                                 event_callbacks=lean_publisher_events())
        self.error_sub = self.create_subscription(LimbError, topics.limb_error(self.limb),
                                                  self._on_error, lockstep_qos(self.lockstep),
                                                  event_callbacks=lean_subscription_events())
        self.get_logger().info(f"limb {self.limb}: {ctype}")

    def _gains(self, ctype: str, config: ControllersConfig):
        """Kernel gains vector of `ctype` in `config` (what the runner builds for a case)."""
        return gains_vector(config.gains(ctype), config.options, self.period)

    # -------------------------------------------------------------------------- parameters
    def _candidate(self, params) -> tuple[str, ControllersConfig]:
        """The (type, config) the node would run after `params`; raises ConfigError if invalid."""
        ctype = self.pending[0] if self.pending else self.controller_type
        values = read_table(self, self.gain_table)
        for p in params:
            if p.name == "controller_type":
                if p.type_ != Parameter.Type.STRING or p.value not in CONTROLLERS:
                    raise ConfigError(f"controller_type: {p.value!r} is not a controller; "
                                      f"allowed: {', '.join(CONTROLLERS)}")
                ctype = p.value
            elif p.name in self.gain_table:
                values[p.name] = tuple(p.value) if isinstance(p.value, (list, tuple)) else p.value
            elif p.name in READ_ONLY:
                raise ConfigError(f"{p.name} is read-only: fixed at start-up (now "
                                  f"{self.get_parameter(p.name).value!r}); allowed at run time: "
                                  f"controller_type and the gains ({RUNTIME_SECTIONS})")
        return ctype, from_parameters(values)

    def set_parameters_atomically(self, parameter_list) -> SetParametersResult:
        """Validate with this node's own reasons first, then let rclpy set the parameters.

        Both parameter services (`set_parameters`, what `ros2 param set` calls, and
        `set_parameters_atomically`) come here. rclpy checks the descriptors (read-only, type,
        range) before any on-set callback and its reasons do not say what is allowed (a wrong
        type reads "expected '3' got '4'"); `_candidate` names the parameter and the allowed
        values, units and range instead. A request that passes is set by rclpy as usual, its
        descriptor checks then agreeing.
        """
        ours = [p for p in parameter_list
                if p.name in self.gain_table or p.name in NODE_PARAMETERS]
        if ours:
            try:
                self._candidate(ours)
            except ConfigError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        return super().set_parameters_atomically(parameter_list)

    def set_parameters(self, parameter_list):
        """One result per parameter, each set on its own as rclpy does, through the checks of
        `set_parameters_atomically`."""
        return [self.set_parameters_atomically([p]) for p in parameter_list]

    def _validate(self, params) -> SetParametersResult:
        try:
            self._candidate(params)
        except ConfigError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _queue(self, params) -> None:
        if not any(p.name == "controller_type" or p.name in self.gain_table for p in params):
            return
        ctype, config = self._candidate([])
        for p in params:
            if p.name == "controller_type":
                ctype = p.value
        if (ctype == self.controller_type and getattr(config, ctype) == getattr(self.config, ctype)
                and config.options == self.config.options):
            # what runs already: no switch (a gain of another controller, or the running type
            # set again, must not restart the running one); a queued switch is called off
            self.pending = None
            self.config = config
            self.get_logger().info(f"limb {self.limb}: {ctype} keeps running, no switch")
            return
        self.pending = (ctype, config)
        self.get_logger().info(f"limb {self.limb}: {ctype} queued for the next step")

    # -------------------------------------------------------------------------- the step
    def _on_error(self, msg: LimbError) -> None:
        if msg.step == self.last_step and self.last_msg is not None:
            self.command_pub.publish(self.last_msg)  # a repeated step: same answer
            return
        if msg.step < self.last_step:
            return
        if not self.ready:
            self.ready = self.command_pub.get_subscription_count() >= self.wait_for_subscribers
            if not self.ready:
                return  # the simulator re-publishes this step until it is answered
        if not (math.isfinite(msg.error) and math.isfinite(msg.error_rate)):
            self.get_logger().error(f"limb {self.limb} step {msg.step}: non-finite error "
                                    f"({msg.error}, {msg.error_rate}); not answered")
            return
        if self.pending is not None:
            # at the step boundary, before this step's update (loop.step.apply_switch)
            ctype, config = self.pending
            self.pending = None
            self.controller.switch(ctype, self._gains(ctype, config),
                                   config.options == self.config.options, msg.error,
                                   msg.error_rate)
            self.controller_type, self.config = ctype, config
            self.epoch += 1
            self.switch_steps.append(int(msg.step))
            self.get_logger().info(f"limb {self.limb}: switched to {ctype} at step {msg.step}")
        u, saturated = self.controller.step(msg.error, msg.error_rate)
        out = self.command_msg          # refilled every step: a publish serializes at once
        out.header.stamp = msg.header.stamp
        out.step = msg.step
        out.voltage = u
        out.saturated = saturated
        out.controller_type = self.controller_type
        out.controller_epoch = self.epoch
        self.command_pub.publish(out)
        self.last_step, self.last_msg = msg.step, out


def limb_from_arguments(argv) -> int | None:
    """The limb of a `-p limb:=N` in ROS arguments, so the node is named limbN_controller."""
    for a in argv:
        if a.startswith("limb:="):
            try:
                return int(a.split(":=", 1)[1])
            except ValueError:
                return None
    return None


def main(args=None) -> int:
    """`ros2 run maryland_sim controller_node --ros-args -p limb:=1` (node limb1_controller)."""
    argv = sys.argv if args is None else args
    try:
        with rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO):
            stop = StopSignal().install()
            try:
                limb = limb_from_arguments(argv)
                node = ControllerNode(limb if limb in topics.LIMBS else None)
            except ConfigError as exc:
                print(f"controller_node: bad configuration: {exc}", file=sys.stderr)
                return 2
            spin_node(node, stop)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
