"""controller_node: one limb's controller, swappable live with `ros2 param set`.

Subscribes /limb{i}/error and publishes /limb{i}/command for the same step. `controller_type`
(pid | fopid | fofp_fopid | llfc) and every gain are parameters. A change is validated in the
on-set callback (a rejected request changes nothing and says what is allowed), queued, and
applied at the next step boundary, atomically: the new controller is activated bumplessly from
the last command before it computes that step. Swaps (a change of type or of the running
controller's gains) come at most once per `min_swap_interval` of sim time: one sooner is
rejected with a reason naming the parameter and counted (`swaps_rejected`), and the controller
stays as it was. The switch, the update and the saturation flag
are the offline runner's own kernels (`maryland_sim.loop.step`, through
`maryland_control.limb.LimbLoop`). Every
command names the controller that made it and the switch epoch, so a bag shows where each switch
happened.

A repeated step (the simulator re-publishes a step it has no commands for yet) is answered with
the command already computed for it; the controller's state advances once per step. A non-finite
error is never fed to the controller nor answered: the simulator then stops naming this limb.

An error message is checked against itself before it reaches the controller: it must carry this
limb (or 0), finite values, and an error equal to its reference minus its position (and the rate
likewise: `loop.step.error_fault`); one that does not is rejected, counted (`rejected`) and
warned about, and the controller's state does not move, so a garbage message on the error topic
never drives the plant. The kernels are compiled before the endpoints exist (a node compiling
from a cold cache is one that is not there yet, never one that is silent). Started as a process
of its own, it exits 0 on the simulator's final /run/status of its run (`ros.run_end`).
"""

from __future__ import annotations

import re
import sys
import time
from typing import Sequence

from rcl_interfaces.msg import SetParametersResult
from rclpy.executors import Executor
from rclpy.publisher import Publisher

from maryland_control.controllers import gains_vector
from maryland_control.gains import ControllersConfig, from_parameters, parameter_table
from maryland_control.limb import LimbLoop, error_fault
from maryland_msgs.msg import LimbCommand, LimbError, RunStatus
from maryland_sim.base import topics
from maryland_sim.base.config import ConfigError, Rig, Run, check_value, flatten
from maryland_sim.base.node_config import ControllerNodeOptions
from maryland_sim.ros.cdr import MessageCodec
from maryland_sim.ros.diagnostics import DIAGNOSTICS, OK, WARN, DiagnosticsPublisher, Report
from maryland_sim.ros.parameters import TypeReasons, adopt_schema, read_table
from maryland_sim.ros.process import NodeUsage, RigNode, run_node
from maryland_sim.ros.qos import (
    STATUS_QOS,
    lean_publisher_events,
    lean_subscription_events,
    lockstep_qos,
)
from maryland_sim.ros.raw_input import RawInput, beyond_step, stop_request
from maryland_sim.ros.rclpy_compat import WithMessageInfo
from maryland_sim.ros.run_end import RunEnd
from maryland_sim.ros.spinning import Latch, StopSignal

#: Fixed at start-up; controller_type and the gains change at run time.
READ_ONLY = ("limb", "run.period", "run.duration", "rig.motor.V_max", "wait_for_subscribers",
             "lockstep", "min_swap_interval")
RUNTIME_SECTIONS = "pid.*, fopid.*, fofp_fopid.*, llfc.*, options.*"
#: The controller's share of the rig and the run (the same declarations the simulator uses).
SHARED = ("run.period", "run.duration", "rig.motor.V_max")


def node_table() -> dict:
    """{name: (default, metadata)} of every parameter a controller node declares."""
    shared = {**flatten(Rig(), "rig"), **flatten(Run(), "run")}
    return {**flatten(ControllerNodeOptions(), ""), **{k: shared[k] for k in SHARED},
            **parameter_table()}


class ControllerNode(RigNode):
    """A decentralised per-limb controller: its limb's error in, its motor voltage out."""

    def __init__(self, limb: int | None = None, node_name: str | None = None, *, defaults=None,
                 **kwargs):
        """`limb`: the limb's default (a given limb:= wins) and, without `node_name`, the name
        limb{limb}_controller; a `-r __node:=` remap wins over both names. Without either, the
        node is /limb_controller; a node named limbN_controller defaults to limb N."""
        name = node_name or (f"limb{limb}_controller" if limb else "limb_controller")
        super().__init__(name, **kwargs)
        self.table = node_table()
        named = re.fullmatch(r"limb([123])_controller", self.get_name())
        defaults = dict(defaults or {})
        defaults.setdefault("limb", int(limb) if limb else int(named[1]) if named else 1)
        given = adopt_schema(self, self.table, read_only=READ_ONLY, defaults=defaults)
        self.gain_table = parameter_table()
        values = read_table(self, self.table)
        self.limb = int(values["limb"])
        self.period = float(values["run.period"])
        # the run's control steps: they size a Grunwald-Letnikov full memory (gl_memory 0)
        self.steps = int(round(float(values["run.duration"]) / self.period))
        self.v_max = float(values["rig.motor.V_max"])
        self.wait_for_subscribers = int(values["wait_for_subscribers"])
        self.lockstep = bool(values["lockstep"])
        self.min_swap_interval = float(values["min_swap_interval"])   # [s] of sim time
        self.swaps_rejected = 0                 # swaps sooner than min_swap_interval
        self.ready = self.wait_for_subscribers == 0
        ctype = values["controller_type"]
        self.config: ControllersConfig = from_parameters(read_table(self, self.gain_table))
        self.controller_type = ctype
        self.controller = LimbLoop(ctype, self._gains(ctype, self.config), self.period,
                                   self.v_max)
        self.epoch = 0
        self.pending: tuple[str, ControllersConfig] | None = None
        self.last_step = -1
        self.last_msg: bytes | None = None      # the last command sent, serialized
        self.switch_steps: list[int] = []
        self.rejected = 0                       # error messages rejected (error_fault)
        self.saturated_steps = 0                # steps whose raw output was clipped
        self.warm_up()

        self.type_reasons = TypeReasons(self, self.table)
        self.add_on_set_parameters_callback(self._validate)
        self.add_post_set_parameters_callback(self._queue)
        # the step's two messages go as their CDR bytes (`ros.cdr`: rclpy's message objects
        # cost more than the rest of the step)
        self.error_codec = MessageCodec(LimbError)
        self.command_codec = MessageCodec(LimbCommand)
        self.frame_id = f"limb{self.limb}"
        self.command_pub = self.create_publisher(LimbCommand, topics.limb_command(self.limb),
                                                 lockstep_qos(self.lockstep),
                                                 event_callbacks=lean_publisher_events())
        self.error_input = RawInput(self, topics.limb_error(self.limb), self.error_codec,
                                    on_stream=self._stop_run)
        self.period_ns = int(round(self.period * 1e9))
        # created to ask the simulator to stop (`_stop_run`)
        self.status_pub: Publisher | None = None
        self.error_sub = self.create_subscription(LimbError, topics.limb_error(self.limb),
                                                  WithMessageInfo(self._on_error),
                                                  lockstep_qos(self.lockstep),
                                                  raw=True,
                                                  event_callbacks=lean_subscription_events())
        # the run's end: the simulator's final status alone (another node's is ignored)
        self.run_end = RunEnd(self, lambda: self.last_step,
                              newest_step=None if self.lockstep else lambda: self.steps)
        self.guard_clock()
        self.health_marks = (time.monotonic(), -1, 0, 0, 0)
        self.diagnostics = DiagnosticsPublisher(
            self, self.health, lambda: topics.stamp_of_step(max(self.last_step, 0),
                                                            self.period_ns))
        if "limb" not in given and not limb and not named:
            self.get_logger().warning(
                f"no limb given: {self.get_fully_qualified_name()} drives limb {self.limb} "
                f"({self.error_sub.topic_name} -> {self.command_pub.topic_name}); give one with "
                f"--ros-args -r __node:=limbN_controller -p limb:=N")
        self.get_logger().info(f"limb {self.limb}: {ctype}")

    def warm_up(self) -> None:
        """Run a scratch copy of the controller once (an update and a switch) before any
        endpoint exists: on a cold numba cache (a fresh install) compiling at step 0 would
        outlast the simulator's command_timeout."""
        ctype = self.controller_type
        scratch = LimbLoop(ctype, self._gains(ctype, self.config), self.period, self.v_max)
        scratch.step(0.0, 0.0)
        scratch.switch(ctype, self._gains(ctype, self.config), True, 0.0, 0.0)

    def in_run(self) -> bool:
        return self.last_step >= 0

    def health(self) -> list[Report]:
        """The controller's /diagnostics: WARN when an error message or a swap was rejected
        since the last report; the law, its epoch, the steps per wall second and the share of
        steps saturated since then."""
        now = time.monotonic()
        wall, step, saturated, rejected, swaps = self.health_marks
        self.health_marks = (now, self.last_step, self.saturated_steps, self.rejected,
                             self.swaps_rejected)
        steps = self.last_step - step
        words = [f"{n} {what} rejected" for n, what in (
            (self.rejected - rejected, "error message(s)"),
            (self.swaps_rejected - swaps, "swap(s)")) if n]
        values = {"controller_type": self.controller_type, "controller_epoch": str(self.epoch),
                  "step": str(self.last_step),
                  "steps_per_wall_s": f"{steps / (now - wall):.1f}" if now > wall else "0",
                  "saturated_share_since_last":
                      f"{(self.saturated_steps - saturated) / steps:.4f}" if steps > 0 else "0",
                  "errors_rejected": str(self.rejected),
                  "swaps_rejected": str(self.swaps_rejected)}
        return [Report(f"limb {self.limb}", WARN if words else OK,
                       "; ".join(words) or f"{self.controller_type}, epoch {self.epoch}", values)]

    def _gains(self, ctype: str, config: ControllersConfig):
        """Kernel gains vector of `ctype` in `config` (what the runner builds for a case)."""
        return gains_vector(config.gains(ctype), config.options, self.period, self.steps)

    # -------------------------------------------------------------------------- parameters
    # rclpy checks a request against the descriptors (read-only, type, range) before it calls
    # the on-set callback, so the callback sees well-typed in-range values and checks what a
    # descriptor cannot say: the controller_type choices, string choices of the options, and
    # the cross-field checks of the gains (omega_low < omega_high). The post-set callback
    # queues what was set, for the next step boundary.
    def _candidate(self, params) -> tuple[str, ControllersConfig]:
        """The (type, config) the node would run after `params`; raises ConfigError if invalid."""
        ctype = self.pending[0] if self.pending else self.controller_type
        values = read_table(self, self.gain_table)
        for p in params:
            if p.name == "controller_type":
                ctype = check_value("controller_type", p.value, "str",
                                    self.table["controller_type"][1])
            elif p.name in self.gain_table:
                values[p.name] = tuple(p.value) if isinstance(p.value, (list, tuple)) else p.value
        return ctype, from_parameters(values)

    def _validate(self, params) -> SetParametersResult:
        try:
            ctype, config = self._candidate(params)
        except ConfigError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        too_soon = self._too_soon(ctype, config)
        if too_soon:
            self.swaps_rejected += 1
            self.get_logger().warning(f"limb {self.limb}: rejected a swap: {too_soon}",
                                      throttle_duration_sec=2.0)
            return SetParametersResult(successful=False, reason=too_soon)
        return SetParametersResult(successful=True)

    def _runs_already(self, ctype: str, config: ControllersConfig) -> bool:
        """Whether (ctype, config) is what runs now: setting it makes no switch."""
        return (ctype == self.controller_type
                and getattr(config, ctype) == getattr(self.config, ctype)
                and config.options == self.config.options)

    def _too_soon(self, ctype: str, config: ControllersConfig) -> str:
        """Why a new switch to (ctype, config) is refused ('' if it is not): it would come
        less than min_swap_interval of sim time after the last switch (a change while a switch
        is queued joins that one; one that makes no switch is never refused)."""
        if self.pending is not None or not self.switch_steps or self._runs_already(ctype, config):
            return ""
        last, at = self.switch_steps[-1], self.last_step + 1   # the step it would apply at
        if (at - last) * self.period >= self.min_swap_interval - 1e-12:
            return ""
        return (f"min_swap_interval = {self.min_swap_interval:g} s: the last swap was at "
                f"t = {last * self.period:.3f} s, this one would be at t = "
                f"{at * self.period:.3f} s (sim time); swap again from t = "
                f"{last * self.period + self.min_swap_interval:.3f} s")

    def _queue(self, params) -> None:
        if not any(p.name == "controller_type" or p.name in self.gain_table for p in params):
            return
        ctype, config = self._candidate([])
        for p in params:
            if p.name == "controller_type":
                ctype = p.value
        if self._runs_already(ctype, config):
            # what runs already: no switch (a gain of another controller, or the running type
            # set again, must not restart the running one); a queued switch is called off
            self.pending = None
            self.config = config
            self.get_logger().info(f"limb {self.limb}: {ctype} keeps running, no switch")
            return
        self.pending = (ctype, config)
        self.get_logger().info(f"limb {self.limb}: {ctype} queued for the next step")

    # -------------------------------------------------------------------------- the step
    def _stop_run(self, reason: str) -> None:
        """Have the simulator end the run with `reason` (a stream of bad error messages)."""
        if self.status_pub is None:
            self.status_pub = self.create_publisher(RunStatus, topics.RUN_STATUS, STATUS_QOS)
        self.status_pub.publish(stop_request(self.last_step, self.period_ns, reason))

    def _on_error(self, data: bytes, info=None) -> None:
        msg = self.error_input.decode(data, info)
        if msg is None:
            return      # dropped (malformed): the simulator re-publishes the step
        if beyond_step(msg.step, self.last_step, self.get_clock().now().nanoseconds,
                       self.period_ns):
            # never answered nor taken as the newest step: the controller still answers the
            # step the rig is at (a peer's error stamped far ahead does not silence it)
            self.error_input.reject(info, f"stamped step {msg.step}, beyond the step the rig "
                                          f"is at ({max(self.last_step, 0)})")
            return
        if msg.step == self.last_step and self.last_msg is not None:
            self.command_pub.publish(self.last_msg)  # a repeated step: same answer
            return
        if msg.step < self.last_step:
            return
        if not self.ready:
            self.ready = self.command_pub.get_subscription_count() >= self.wait_for_subscribers
            if not self.ready:
                return  # the simulator re-publishes this step until it is answered
        fault = error_fault(self.limb, msg.limb, msg.error, msg.error_rate, msg.reference,
                            msg.reference_rate, msg.position, msg.velocity)
        if fault:
            self.rejected += 1
            self.get_logger().error(f"limb {self.limb} step {msg.step}: rejected an error "
                                    f"message: {fault}; not answered",
                                    throttle_duration_sec=2.0)
            return
        if self.pending is not None:
            # at the step boundary, before this step's update (limb.apply_switch)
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
        self.saturated_steps += bool(saturated)
        out = self.command_codec.encode(msg.header_stamp_sec, msg.header_stamp_nanosec,
                                        self.frame_id, msg.step, self.limb, u, saturated,
                                        self.controller_type, self.epoch)
        self.command_pub.publish(out)
        self.last_step, self.last_msg = msg.step, out

    # ------------------------------------------------------------------------ process
    def end_latches(self) -> Sequence[Latch]:
        """A controller in a process of its own ends with its run (`ros.run_end`)."""
        return (self.run_end.ended,)

    def after_spin(self, executor: Executor, stop: StopSignal) -> int:
        """Ended with its run: its last commands reach a recorder before the node goes."""
        self.run_end.wait_for_readers([self.command_pub])
        return 0


def main(args=None) -> int:
    """`ros2 run maryland_sim controller_node --ros-args -r __node:=limb1_controller -p limb:=1`.

    The node's name comes from the remap (default /limb_controller); a node named
    limbN_controller drives limb N unless limb:= says otherwise. Bad input ends with one line
    and exit 2."""
    return run_node("controller_node", ControllerNode, args, usage=NodeUsage(
        __doc__, node_table, subscribes=[topics.LIMB_ERROR, topics.CLOCK],
        publishes=[topics.LIMB_COMMAND, DIAGNOSTICS]))


if __name__ == "__main__":
    sys.exit(main())
