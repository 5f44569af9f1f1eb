"""The simulator's health reports (nodes/sim/health.py) driven without DDS: a stale limb, a
rejected command, a clipped one, the fresh share and the step rate, at the thresholds the node
warns by in its log."""

from maryland_sim.nodes.sim.free_running import FreeRunningStepping
from maryland_sim.nodes.sim.health import ERROR, OK, WARN, SimHealth
from maryland_sim.nodes.sim.lockstep import LockstepStepping
from test_sim_stepping import V_MAX, answer, make


def levels(reports):
    return {r.name: r.level for r in reports}


def test_a_limb_the_step_waits_on_is_warn_after_resend_period_and_error_after_the_timeout():
    s, port, graph, logger, clock = make(LockstepStepping, steps=100, resend_period=0.25,
                                         command_timeout=5.0)
    health = SimHealth(s, lockstep=True)
    s.on_timer(clock.now)
    answer(s, 0, limbs=(2, 3))
    clock.now += 0.2
    assert set(levels(health.reports(clock.now, None)).values()) == {OK}
    clock.now += 0.2
    reports = health.reports(clock.now, None)
    assert levels(reports) == {"run": OK, "limb 1": WARN, "limb 2": OK, "limb 3": OK}
    assert reports[1].message == "waiting 0.4 s for its command of step 0"
    clock.now += 5.0
    assert levels(health.reports(clock.now, None))["limb 1"] == ERROR


def test_rejected_and_clipped_commands_are_counted_since_the_last_report():
    s, port, graph, logger, clock = make(LockstepStepping, steps=100)
    health = SimHealth(s, lockstep=True)
    s.on_timer(clock.now)
    clock.now += 0.5
    s.on_command(2, 2, 0, float("nan"), b"g2")                  # rejected
    answer(s, 0, voltages=(1.0, 2.0 * V_MAX, 3.0))              # limb 2 clipped
    answer(s, 1)
    reports = health.reports(clock.now, None)
    limb2 = reports[2]
    assert limb2.level == WARN and limb2.message == "1 command(s) rejected"
    assert limb2.values["rejected"] == "1" and limb2.values["clipped"] == "1"
    assert limb2.values["clipped_share_since_last"] == "0.5000"          # 1 of 2 steps
    assert reports[0].values["steps_per_wall_s"] == "4.0"                 # 2 steps in 0.5 s
    clock.now += 0.5
    answer(s, 2)
    assert health.reports(clock.now, None)[2].level == OK                # nothing new


def test_a_failed_run_is_error_with_its_reason():
    s, port, graph, logger, clock = make(LockstepStepping, steps=10)
    health = SimHealth(s, lockstep=True)
    run = health.reports(clock.now, "limb 2 is silent")[0]
    assert (run.level, run.message) == (ERROR, "limb 2 is silent")


def test_free_running_a_limb_below_fresh_warning_is_warn_and_the_lag_is_reported():
    s, port, graph, logger, clock = make(FreeRunningStepping, steps=1000, fresh_warning=0.99)
    health = SimHealth(s, lockstep=False)
    s.on_timer(clock.now)
    for k in range(20):
        answer(s, k, limbs=(1, 2) if k % 2 else (1, 2, 3))       # limb 3: every other step
        clock.now += 0.01
        s.on_timer(clock.now)
    reports = health.reports(clock.now, None)
    assert levels(reports)["limb 1"] == OK and levels(reports)["limb 3"] == WARN
    assert "fresh (below fresh_warning 99 %)" in reports[3].message
    assert float(reports[3].values["fresh_share_since_last"]) < 0.6
    assert "lag_behind_wall_s" in reports[0].values
