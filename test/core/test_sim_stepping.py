"""The simulator's two stepping strategies driven without rclpy or DDS: commands and wall-clock
ticks in, what they have the node publish, integrate and end out (a recording port and graph)."""

import math
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

from maryland_sim.base.config import Run
from maryland_sim.base.node_config import SimOptions
from maryland_sim.nodes.sim.free_running import FreeRunningStepping
from maryland_sim.nodes.sim.inbox import SOURCE_COMMAND, SOURCE_FALLBACK, SOURCE_HELD
from maryland_sim.nodes.sim.lockstep import LockstepStepping

V_MAX = 10.0
GIDS = [b"g1", b"g2", b"g3"]


class Clock:
    """A wall clock the test moves."""

    def __init__(self):
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


class Port:
    """Records what the strategy has the node do."""

    def __init__(self):
        self.published, self.integrated, self.failures, self.syncs = [], [], [], []
        self.completed = False
        self.stepping = None

    def publish_state(self):
        self.published.append(self.stepping.k)

    def integrate(self, u):
        self.integrated.append((self.stepping.k, np.array(u)))
        return True

    def complete(self):
        self.completed = True

    def fail(self, why, limb=0):
        self.failures.append((why, limb))

    def wait_until_received(self, timeout):
        self.syncs.append((self.stepping.k, timeout))
        return True


class Graph:
    """A graph whose answers the test sets; records the questions that name culprits."""

    def __init__(self, ready=True, matched=(1, 1, 1), still_publishing=True):
        self.is_ready, self.matched, self.still_publishing = ready, list(matched), still_publishing
        self.asked = []

    def ready(self):
        return self.is_ready

    def waiting_for(self):
        return ["no controller for limb 2"]

    def silence(self, k, inboxes, timeout):
        silent = [str(i + 1) for i, b in enumerate(inboxes) if not b.have]
        return f"no command from limb {', '.join(silent)} for step {k} within {timeout:g} s"

    def matched_publishers(self, limb):
        return self.matched[limb - 1]

    def second_source(self, limb, step, before, gid):
        self.asked.append(("second_source", limb, step, before, gid))
        return f"limb {limb}: two sources" if self.still_publishing else ""

    def conflicting_commands(self, limb, step, applied, voltage):
        self.asked.append(("conflict", limb, step, applied, voltage))
        return f"two different commands for step {step} ({applied:g} V, then {voltage:g} V)"


class Logger:
    def __init__(self):
        self.infos, self.warnings = [], []

    def info(self, message, **kwargs):
        self.infos.append(message)
        return True

    def warning(self, message, **kwargs):
        self.warnings.append(message)
        return True


def make(strategy, graph=None, steps=4, **options):
    run = Run(period=0.01, duration=0.01 * steps)
    opts = replace(SimOptions(), **options)
    port, graph, logger, clock = Port(), graph or Graph(), Logger(), Clock()
    s = strategy(opts, run, V_MAX, port, graph, logger, clock=clock)
    port.stepping = s
    return s, port, graph, logger, clock


def wait(s, clock, seconds, tick=0.05):
    """`seconds` of wall time with the node's timer ticking every `tick` s."""
    end = clock.now + seconds
    while clock.now < end - 1e-12:
        clock.now = min(clock.now + tick, end)
        s.on_timer(clock.now)


def answer(s, step, voltages=(1.0, 2.0, 3.0), limbs=(1, 2, 3)):
    for limb in limbs:
        s.on_command(limb, limb, step, voltages[limb - 1], GIDS[limb - 1])


# ------------------------------------------------------------------------------------ lockstep
def test_lockstep_publishes_step_0_once_the_graph_is_ready():
    s, port, graph, logger, clock = make(LockstepStepping, Graph(ready=False))
    s.on_timer(clock.now)
    assert port.published == [] and not s.started
    graph.is_ready = True
    s.on_timer(clock.now)
    assert port.published == [0] and s.started


def test_lockstep_gives_up_after_startup_timeout_naming_what_is_missing():
    s, port, graph, logger, clock = make(LockstepStepping, Graph(ready=False),
                                         startup_timeout=2.0)
    wait(s, clock, 1.0)
    assert port.failures == []
    wait(s, clock, 1.5)
    assert port.failures[:1] == [("after 2 s (startup_timeout): no controller for limb 2", 0)]


def test_lockstep_integrates_a_step_once_its_three_commands_are_in():
    s, port, graph, logger, clock = make(LockstepStepping)
    s.on_timer(clock.now)
    answer(s, 0, limbs=(1, 2))
    assert port.integrated == []
    answer(s, 0, limbs=(3,))
    assert [k for k, _ in port.integrated] == [0]
    assert port.integrated[0][1].tolist() == [1.0, 2.0, 3.0]
    assert s.k == 1 and port.published == [0, 1]
    assert all(not b.have for b in s.inboxes) and all(b.answered for b in s.inboxes)
    assert [b.source_gid for b in s.inboxes] == GIDS
    assert all(b.source == SOURCE_COMMAND and b.source_step == 0 for b in s.inboxes)


def test_lockstep_completes_after_the_last_step():
    s, port, graph, logger, clock = make(LockstepStepping, steps=3)
    s.on_timer(clock.now)
    for k in range(3):
        clock.now += 0.5
        answer(s, k)
    assert port.completed and s.k == 3 and port.published == [0, 1, 2]
    assert s.wall_time == pytest.approx(1.5)
    assert s.log_summary() == "{'resends': 0, 'duplicates': 0, 'stalls': 0}"
    assert s.reason_summary() == ""


def test_lockstep_counts_a_repeat_and_stops_at_a_different_command_for_the_step():
    s, port, graph, logger, clock = make(LockstepStepping)
    s.on_timer(clock.now)
    answer(s, 0)
    answer(s, 0, limbs=(2,))                      # a resend of step 0 answered again
    assert s.stats["duplicates"] == 1 and s.inboxes[1].other_step == 0
    answer(s, 1, limbs=(1,))
    answer(s, 1, voltages=(4.0, 0, 0), limbs=(1,))
    assert port.failures == [("two different commands for step 1 (1 V, then 4 V)", 1)]
    assert graph.asked[-1] == ("conflict", 1, 1, 1.0, 4.0)


def test_lockstep_rejects_a_step_ahead_and_a_command_fault_and_waits_on():
    s, port, graph, logger, clock = make(LockstepStepping)
    s.on_timer(clock.now)
    s.on_command(2, 2, 1, 1.0, GIDS[1])            # ahead of the rig
    assert s.inboxes[1].rejected == 1 and s.inboxes[1].rejected_now is None
    s.on_command(2, 3, 0, 1.0, GIDS[1])            # carries another limb
    s.on_command(3, 3, 0, math.nan, GIDS[2])       # not finite
    assert [b.rejected for b in s.inboxes] == [0, 2, 1]
    assert s.inboxes[1].rejected_now == "it carries limb 3"
    assert logger.warnings[0] == ("limb 2: rejected a command for step 1: it answers step 1 "
                                  "while the rig is at step 0; the step waits for a valid "
                                  "command")
    answer(s, 0)
    assert s.k == 1 and s.inboxes[1].rejected_now is None   # forgotten with the step


def test_lockstep_counts_a_voltage_beyond_v_max_and_applies_it_for_the_plant_to_clip():
    s, port, graph, logger, clock = make(LockstepStepping)
    s.on_timer(clock.now)
    answer(s, 0, voltages=(25.0, 2.0, 3.0))
    assert s.inboxes[0].clipped == 1 and port.integrated[0][1][0] == 25.0
    assert "beyond +/- 10 V" in logger.warnings[0]


def test_lockstep_resends_a_waiting_step_then_stops_naming_the_silent_limb():
    s, port, graph, logger, clock = make(LockstepStepping, command_timeout=1.0,
                                         startup_timeout=1.0, resend_period=0.25)
    s.on_timer(clock.now)
    answer(s, 0)
    answer(s, 1, limbs=(1, 3))
    wait(s, clock, 0.3, tick=0.15)
    assert s.stats["resends"] == 1 and port.published == [0, 1, 1]
    wait(s, clock, 0.6, tick=0.15)
    assert port.failures == []
    wait(s, clock, 0.15, tick=0.15)
    # one silent limb: the run's status names it in its `limb` field too
    assert port.failures == [("no command from limb 2 for step 1 within 1 s", 2)]


def test_lockstep_stopping_for_two_silent_limbs_names_them_in_the_reason_only():
    s, port, graph, logger, clock = make(LockstepStepping, command_timeout=1.0,
                                         startup_timeout=1.0)
    s.on_timer(clock.now)
    answer(s, 0)
    answer(s, 1, limbs=(3,))
    wait(s, clock, 1.05)
    assert port.failures[:1] == [("no command from limb 1, 2 for step 1 within 1 s", 0)]


def test_lockstep_gives_a_limb_that_never_answered_the_startup_timeout():
    s, port, graph, logger, clock = make(LockstepStepping, command_timeout=1.0,
                                         startup_timeout=5.0)
    s.on_timer(clock.now)
    answer(s, 0, limbs=(1, 3))
    wait(s, clock, 2.0)
    assert port.failures == []
    wait(s, clock, 3.05)
    assert port.failures[:1] == [("no command from limb 2 for step 0 within 5 s", 2)]


def test_lockstep_leaves_its_own_stall_out_of_the_timeout():
    """The simulator's process not scheduled for 2 s (a gap between ticks beyond STALL_GAP)
    with a 1 s command_timeout: the command queued meanwhile is taken, the run goes on; the
    limbs' own silence, ticked through, still times out."""
    s, port, graph, logger, clock = make(LockstepStepping, command_timeout=1.0,
                                         startup_timeout=1.0)
    clock.now += 0.5                               # the node's start-up before its first tick
    s.on_timer(clock.now)
    assert s.stats["stalls"] == 0
    answer(s, 0)
    clock.now += 2.0
    s.on_timer(clock.now)                          # the tick after the stall
    assert port.failures == [] and s.stats["stalls"] == 1
    answer(s, 1)                                   # what came in during the stall
    assert s.k == 2
    wait(s, clock, 1.05)
    assert port.failures[:1] == [("no command from limb 1, 2, 3 for step 2 within 1 s", 0)]


def test_lockstep_waits_for_the_readers_every_sync_every_steps():
    s, port, graph, logger, clock = make(LockstepStepping, steps=6, sync_every=2,
                                         command_timeout=3.0)
    s.on_timer(clock.now)
    for k in range(6):
        answer(s, k)
    assert port.syncs == [(2, 3.0), (4, 3.0)]


def test_a_second_publisher_of_a_limb_stops_the_run_unless_the_first_is_gone():
    s, port, graph, logger, clock = make(LockstepStepping)
    s.on_timer(clock.now)
    answer(s, 0)
    s.on_command(2, 2, 1, 2.0, b"other")
    assert port.failures == [("limb 2: two sources", 2)] and not s.inboxes[1].have
    assert graph.asked == [("second_source", 2, 1, GIDS[1], b"other")]
    s, port, graph, logger, clock = make(LockstepStepping, Graph(still_publishing=False))
    s.on_timer(clock.now)
    answer(s, 0)
    s.on_command(2, 2, 1, 2.0, b"restarted")
    assert port.failures == [] and s.inboxes[1].source_gid == b"restarted"


def test_lockstep_takes_a_verdict_only_for_the_step_it_is_at():
    s, port, graph, logger, clock = make(LockstepStepping)
    assert not s.takes_verdict(0)                 # not started: a stale verdict
    s.on_timer(clock.now)
    answer(s, 0)
    assert s.takes_verdict(1) and not s.takes_verdict(0) and not s.takes_verdict(2)


# ------------------------------------------------------------------------------- free-running
def start_free(**options):
    """A free-running strategy past its start handshake: step 0 answered, the first tick run."""
    s, port, graph, logger, clock = make(FreeRunningStepping, **options)
    s.on_timer(clock.now)                         # publishes step 0
    answer(s, 0)
    clock.now += 0.01
    s.on_timer(clock.now)                         # integrates step 0
    return s, port, graph, logger, clock


def test_free_running_starts_without_the_graph_after_command_timeout_naming_absent_limbs():
    s, port, graph, logger, clock = make(FreeRunningStepping, Graph(ready=False, matched=(1, 0, 1)),
                                         command_timeout=1.0)
    s.on_timer(clock.now)
    assert port.published == [] and not s.started
    clock.now += 1.5
    s.on_timer(clock.now)
    assert s.started and s.priming and port.published == [0]
    assert logger.warnings == ["free-running start without a controller for limb 2 (0 V "
                               "until one answers)"]


def test_free_running_re_sends_step_0_until_its_commands_are_in():
    s, port, graph, logger, clock = make(FreeRunningStepping, resend_period=0.25)
    s.on_timer(clock.now)
    answer(s, 0, limbs=(1, 2))
    clock.now += 0.3
    s.on_timer(clock.now)
    assert port.published == [0, 0] and port.integrated == [] and s.priming
    answer(s, 0, limbs=(2, 3))                    # limb 2's again: not stale while priming
    clock.now += 0.01
    s.on_timer(clock.now)
    assert not s.priming and [k for k, _ in port.integrated] == [0]
    assert s.command_stats.stale == [0, 0, 0] and s.command_stats.fresh == [1, 1, 1]


def test_free_running_applies_fresh_held_and_fallback_voltages_and_counts_them():
    s, port, graph, logger, clock = start_free(command_timeout=0.05)
    stats = s.command_stats
    answer(s, 1, limbs=(1,))                      # limb 1 fresh; 2 and 3 hold step 0's
    clock.now += 0.01
    s.on_timer(clock.now)
    assert port.integrated[-1][1].tolist() == [1.0, 2.0, 3.0]
    assert [b.source for b in s.inboxes] == [SOURCE_COMMAND, SOURCE_HELD, SOURCE_HELD]
    answer(s, 1, limbs=(2,))                      # late: step 1 was integrated without it
    assert stats.late == [0, 1, 0]
    clock.now += 0.035                            # limb 3 silent beyond the timeout
    s.on_timer(clock.now)
    assert port.integrated[-1][1].tolist() == [1.0, 2.0, 0.0]
    assert s.inboxes[2].source == SOURCE_FALLBACK and s.inboxes[2].source_gid == b""
    assert stats.steps == 3 and stats.fresh == [2, 1, 1] and stats.fallback == [0, 0, 1]
    assert stats.held == [1, 2, 1] and stats.overruns == 1
    for i in range(3):
        assert stats.fresh[i] + stats.held[i] + stats.fallback[i] == stats.steps


def test_free_running_ignores_a_step_ahead_and_a_repeat():
    s, port, graph, logger, clock = start_free()
    answer(s, 5, limbs=(1,))
    answer(s, 0, limbs=(2,))
    assert s.command_stats.ahead == [1, 0, 0] and s.command_stats.stale == [0, 1, 0]
    assert s.inboxes[0].voltage == 1.0 and s.inboxes[0].last_command_step == 0


def test_free_running_warns_when_a_second_of_steps_was_not_fresh_enough():
    s, port, graph, logger, clock = start_free(fresh_warning=0.9)
    s.steps = 1000                                # run on past the window of 100 steps
    for _ in range(99):
        clock.now += 0.01
        s.on_timer(clock.now)                     # no commands: held, then fallback
    assert len(logger.warnings) == 1
    assert logger.warnings[0].startswith("free-running: only 1.00 % of the limb-steps of "
                                         "steps 0-99 had a fresh command")


def test_free_running_completes_with_its_summary():
    s, port, graph, logger, clock = start_free()
    for k in range(1, 4):
        answer(s, k)
        clock.now += 0.01
        s.on_timer(clock.now)
    assert port.completed and s.k == 4 and s.command_stats.fresh == [4, 4, 4]
    assert s.reason_summary() == " free-running: " + s.command_stats.summary()
    assert s.command_stats.as_dict()["missing"] == [0, 0, 0]


def test_free_running_takes_a_verdict_for_any_step_up_to_the_current_one():
    s, port, graph, logger, clock = start_free()
    assert s.takes_verdict(0) and s.takes_verdict(1) and not s.takes_verdict(2)


def test_the_strategies_import_no_rclpy():
    code = ("import sys, maryland_sim.nodes.sim.lockstep, maryland_sim.nodes.sim.free_running; "
            "sys.exit('rclpy' in sys.modules)")
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0
