"""maryland analyze reports what the simulator applied and says when a run was cut or not fresh.

The bags are written with the project's writer as the rig records them; each test names the
warning it expects (README, "What happens when...")."""

import dataclasses

import numpy as np
import pytest

from bag_helpers import PERIOD, PERIOD_NS, series_messages, synthetic_series
from maryland_sim.bags import analysis as A
from maryland_sim.bags import bagio
from maryland_sim.bags.typestore import message, rig_typestore

N = 200


def write_bag(path, series, extra=(), status=None, status_topic=True, applied=None,
              later_statuses=()):
    """A one-limb bag of `series`; `extra` (ns, cmd) commands written just before the real
    command of their step; `status` a RunStatus reason ('completed') or None (topic left
    empty, or absent when not `status_topic`); `applied` the simulator's record of limb 1 as
    (voltage, source, publisher) per step, or None (no run/applied_commands topic);
    `later_statuses` (state, step) statuses written after it, each stamped at its step."""
    msgs = list(series_messages(series, 1, PERIOD_NS))
    types = rig_typestore().types
    with bagio.BagWriter(path) as bag:
        bag.add_topic("/limb1/error", A.ERROR_TYPE)
        bag.add_topic("/limb1/command", A.COMMAND_TYPE)
        if status_topic:
            bag.add_topic("/run/status", A.STATUS_TYPE)
        if applied is not None:
            bag.add_topic("/run/applied_commands", A.APPLIED_TYPE)
            for k, (v, source, publisher) in enumerate(applied):
                ns = k * PERIOD_NS
                hdr = types["std_msgs/msg/Header"](
                    stamp=types["builtin_interfaces/msg/Time"](sec=0, nanosec=ns), frame_id="base")
                rec = message(A.APPLIED_TYPE, header=hdr, step=k,
                              voltage=np.array([min(max(v, -24.0), 24.0), 0.0, 0.0]),
                              clipped=np.array([abs(v) > 24.0, False, False]),
                              source=np.array([source, 0, 0], dtype=np.uint8),
                              command_step=np.array([k, k, k], dtype=np.uint64),
                              publisher=[publisher, "/limb2_controller", "/limb3_controller"])
                bag.write("/run/applied_commands", ns, bagio.serialize(rec, A.APPLIED_TYPE))
        for ns, err, cmd in msgs:
            bag.write("/limb1/error", ns, bagio.serialize(err, A.ERROR_TYPE))
            for step, bad in extra:
                if step == cmd.step:
                    bag.write("/limb1/command", ns, bagio.serialize(bad(cmd), A.COMMAND_TYPE))
            bag.write("/limb1/command", ns, bagio.serialize(cmd, A.COMMAND_TYPE))
        if status is not None:
            types = rig_typestore().types
            stamp = types["builtin_interfaces/msg/Time"](sec=0, nanosec=N * PERIOD_NS)
            hdr = types["std_msgs/msg/Header"](stamp=stamp, frame_id="base")
            st = message(A.STATUS_TYPE, header=hdr, state="completed", step=N, limb=0,
                         reason=status)
            bag.write("/run/status", N * PERIOD_NS, bagio.serialize(st, A.STATUS_TYPE))
        for state, step in later_statuses:
            stamp = types["builtin_interfaces/msg/Time"](sec=step * PERIOD_NS // 10 ** 9,
                                                         nanosec=step * PERIOD_NS % 10 ** 9)
            hdr = types["std_msgs/msg/Header"](stamp=stamp, frame_id="base")
            st = message(A.STATUS_TYPE, header=hdr, state=state, step=step, limb=0,
                         reason="spoofed")
            bag.write("/run/status", step * PERIOD_NS, bagio.serialize(st, A.STATUS_TYPE))
    return path


def load(path):
    return A.load_bag(path, A.TopicNames(limbs=(1,)), period=PERIOD)


def test_commands_the_simulator_rejects_are_left_out_of_the_figures(tmp_path):
    series = synthetic_series(N, seed=3, limbs=(1,))[1]
    extra = [(40, lambda c: dataclasses.replace(c, voltage=float("nan"))),
             (41, lambda c: dataclasses.replace(c, limb=2, voltage=99.0))]
    got, info = load(write_bag(tmp_path / "bag", series, extra, status_topic=False))
    np.testing.assert_array_equal(got[1].voltage, series.voltage)
    assert "limb 1: 2 command(s) the simulator rejects, left out (the first for step 40: its " \
           "voltage is not finite (nan))" in info.warnings
    assert info.limbs[1].conflicting_commands == 0


def test_a_command_beyond_v_max_counts_with_the_applied_voltage(tmp_path):
    series = synthetic_series(N, seed=4, limbs=(1,))[1]
    v = series.voltage.copy()
    v[10] = 1e9
    series = dataclasses.replace(series, voltage=v, saturated=np.zeros(N, dtype=bool))
    got, info = load(write_bag(tmp_path / "bag", series, status_topic=False))
    assert got[1].voltage[10] == 24.0 and got[1].saturated[10]
    assert "limb 1: 1 command(s) beyond +/- 24 V (the first 1e+09 V for step 10); the figures " \
           "take them clipped, as the motor applies them" in info.warnings
    entry = A.analyze(tmp_path / "bag", A.TopicNames(limbs=(1,)), period=PERIOD).bags[0]
    total = entry.limbs[1].total
    assert total.effort == pytest.approx(float(np.sum(np.clip(v, -24, 24) ** 2)), rel=1e-12)
    assert total.saturated_time == pytest.approx(PERIOD)


def test_a_bag_whose_run_status_holds_nothing_says_the_run_was_cut(tmp_path):
    series = synthetic_series(N, seed=5, limbs=(1,))[1]
    _, info = load(write_bag(tmp_path / "bag", series))
    assert ("/run/status holds no message: the run never ended in this bag (the simulator was "
            "killed, or the recording stopped early); the figures cover the steps recorded"
            in info.warnings)


def test_a_status_beyond_the_last_recorded_step_is_not_believed(tmp_path):
    """A "completed at step 999999" after the run's own final status (the recorded steps end
    at N - 1) is left out with a warning: the run's status stays the simulator's."""
    series = synthetic_series(N, seed=5, limbs=(1,))[1]
    _, info = load(write_bag(tmp_path / "bag", series, status=f"{N} steps",
                             later_statuses=[("completed", 999_999), ("unstable", N + 2)]))
    assert (info.status.state, info.status.step, info.status.reason) == ("completed", N,
                                                                         f"{N} steps")
    assert (f"/run/status: 2 status(es) for a step beyond the last one recorded ({N - 1}) not "
            f"believed (the first: 'unstable' at step {N + 2}, 'spoofed')" in info.warnings)
    _, alone = load(write_bag(tmp_path / "bag2", series, later_statuses=[("completed", 999_999)]))
    assert alone.status is None


def test_a_free_running_run_that_was_not_all_fresh_is_a_warning(tmp_path):
    """The simulator's final status of a free-running run carries its freshness count; a run
    with stale commands is not a lockstep run, and the analysis says so."""
    series = synthetic_series(N, seed=6, limbs=(1,))[1]
    reason = (f"{N} steps free-running: fresh 49.75 % of limb-steps, all three fresh 20.00 % of "
              f"steps; per limb 1/2/3: ...")
    _, info = load(write_bag(tmp_path / "bag", series, status=reason))
    assert info.status.reason == reason
    assert (f"free-running run: only 49.75 % of the commands were fresh, the rest held or 0 V "
            f"(the simulator's count: {reason}); the figures are not a lockstep run's"
            in info.warnings)
    _, fresh = load(write_bag(tmp_path / "bag2", series, status=f"{N} steps"))
    assert fresh.warnings == []


def test_the_applied_record_gives_the_figures_and_names_another_publisher(tmp_path):
    """Ten steps of limb 1 applied a peer's 10 V command instead of the controller's recorded
    one: the figures take the applied voltage, the segment counts whose commands were applied,
    and two warnings name the peer and the steps."""
    series = synthetic_series(N, seed=7, limbs=(1,))[1]
    applied = [(10.0, 0, "/intruder") if 50 <= k < 60 else (float(v), 0, "/limb1_controller")
               for k, v in enumerate(series.voltage)]
    got, info = load(write_bag(tmp_path / "bag", series, status_topic=False, applied=applied))
    want = series.voltage.copy()
    want[50:60] = 10.0
    np.testing.assert_array_equal(got[1].voltage, want)
    assert ("limb 1: at 10 step(s) the recorded command is not the voltage the simulator "
            "applied (the first step 50): another publisher's command was applied; the figures "
            "take the applied voltage") in info.warnings
    assert ("limb 1: the simulator applied the commands of /intruder at 10 step(s), besides "
            "those of /limb1_controller (190); the segments name the controller of the recorded "
            "commands, the figures take the applied voltages") in info.warnings
    entry = A.analyze(tmp_path / "bag", A.TopicNames(limbs=(1,)), period=PERIOD).bags[0]
    seg, = entry.limbs[1].segments
    assert seg.applied_from == {"/intruder": 10, "/limb1_controller": 190}
    assert entry.limbs[1].total.effort == pytest.approx(float(np.sum(want ** 2)), rel=1e-12)


def test_the_applied_record_of_a_clean_run_changes_nothing_and_names_the_controller(tmp_path):
    series = synthetic_series(N, seed=8, limbs=(1,))[1]
    applied = [(float(v), 0, "/limb1_controller") for v in series.voltage]
    got, info = load(write_bag(tmp_path / "bag", series, status_topic=False, applied=applied))
    np.testing.assert_array_equal(got[1].voltage, series.voltage)
    assert info.warnings == [] and info.notes == []
    assert set(info.publishers[1]) == {"/limb1_controller"}


def test_a_free_running_record_of_held_and_fallback_steps_is_what_the_figures_take(tmp_path):
    """Free-running, a step may hold an older command or fall back to 0 V: the recorded command
    of the step was never applied, the record's voltage was."""
    series = synthetic_series(N, seed=9, limbs=(1,))[1]
    v = series.voltage
    applied = [(float(v[k - 1]), 1, "/limb1_controller") if k in (20, 21) else
               (0.0, 2, "") if k == 30 else (float(v[k]), 0, "/limb1_controller")
               for k in range(N)]
    got, info = load(write_bag(tmp_path / "bag", series, status_topic=False, applied=applied))
    assert got[1].voltage[20] == v[19] and got[1].voltage[21] == v[20] and got[1].voltage[30] == 0
    assert info.warnings == []
    assert info.notes == ["limb 1: free-running, 2 step(s) applied an older command held and 1 "
                          "0 V (no command within command_timeout), as the simulator recorded "
                          "them"]
    assert (info.publishers[1] == "").sum() == 1


def write_clock_switch_bag(path, n: int, switch_at: int | None):
    """A bag of limb 1..3 errors and commands whose bag times are the stamps (sim time) up to
    message `switch_at` and wall-clock times from there on (None: sim time throughout)."""
    store = rig_typestore()
    wall0 = 1_765_000_000_000_000_000
    series = synthetic_series(n)
    with bagio.BagWriter(path, "mcap") as bag:
        for i in (1, 2, 3):
            bag.add_topic(f"/limb{i}/error", A.ERROR_TYPE)
            bag.add_topic(f"/limb{i}/command", A.COMMAND_TYPE)
        for i in (1, 2, 3):
            for k, (ns, err, cmd) in enumerate(series_messages(series[i], i, PERIOD_NS,
                                                               store)):
                at = ns if switch_at is None or k < switch_at else wall0 + ns
                bag.write(f"/limb{i}/error", at, bytes(store.serialize_cdr(err, A.ERROR_TYPE)))
                bag.write(f"/limb{i}/command", at,
                          bytes(store.serialize_cdr(cmd, A.COMMAND_TYPE)))
    return path


def test_a_recorder_clock_switched_mid_run_is_named_per_topic(tmp_path):
    """Bag times that leave sim time part-way (the recorder's use_sim_time set mid-run) are
    one warning per topic naming the message it happened at; the figures still come from the
    stamps."""
    series, info = A.load_bag(write_clock_switch_bag(tmp_path / "bag", 400, 250))
    switched = [w for w in info.warnings if "the recorder's clock changed during the run" in w]
    assert len(switched) == 6, info.warnings
    assert any(w.startswith("/limb1/error: 150 of 400 messages") and "from message 250 on" in w
               for w in switched), switched
    assert len(series[1]) == 400


def test_one_clock_throughout_is_not_a_clock_change(tmp_path):
    _series, info = A.load_bag(write_clock_switch_bag(tmp_path / "bag", 400, None))
    assert not [w for w in info.warnings if "clock changed" in w], info.warnings
    _series, info = A.load_bag(write_clock_switch_bag(tmp_path / "wall", 400, 0))  # wall only
    assert not [w for w in info.warnings if "clock changed" in w], info.warnings
