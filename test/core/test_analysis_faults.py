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


def write_bag(path, series, extra=(), status=None, status_topic=True):
    """A one-limb bag of `series`; `extra` (ns, cmd) commands written just before the real
    command of their step; `status` a RunStatus reason ('completed') or None (topic left
    empty, or absent when not `status_topic`)."""
    msgs = list(series_messages(series, 1, PERIOD_NS))
    with bagio.BagWriter(path) as bag:
        bag.add_topic("/limb1/error", A.ERROR_TYPE)
        bag.add_topic("/limb1/command", A.COMMAND_TYPE)
        if status_topic:
            bag.add_topic("/run/status", A.STATUS_TYPE)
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
    entry = A.analyze(tmp_path / "bag", A.TopicNames(limbs=(1,)), period=PERIOD)["bags"][0]
    total = entry["limbs"]["1"]["total"]
    assert total["effort"] == pytest.approx(float(np.sum(np.clip(v, -24, 24) ** 2)), rel=1e-12)
    assert total["saturated_time"] == pytest.approx(PERIOD)


def test_a_bag_whose_run_status_holds_nothing_says_the_run_was_cut(tmp_path):
    series = synthetic_series(N, seed=5, limbs=(1,))[1]
    _, info = load(write_bag(tmp_path / "bag", series))
    assert ("/run/status holds no message: the run never ended in this bag (the simulator was "
            "killed, or the recording stopped early); the figures cover the steps recorded"
            in info.warnings)


def test_a_free_running_run_that_was_not_all_fresh_is_a_warning(tmp_path):
    """The simulator's final status of a free-running run carries its freshness count; a run
    with stale commands is not a lockstep run, and the analysis says so."""
    series = synthetic_series(N, seed=6, limbs=(1,))[1]
    reason = (f"{N} steps free-running: fresh 49.75 % of limb-steps, all three fresh 20.00 % of "
              f"steps; per limb 1/2/3: ...")
    _, info = load(write_bag(tmp_path / "bag", series, status=reason))
    assert info.status["reason"] == reason
    assert (f"free-running run: only 49.75 % of the commands were fresh, the rest held or 0 V "
            f"(the simulator's count: {reason}); the figures are not a lockstep run's"
            in info.warnings)
    _, fresh = load(write_bag(tmp_path / "bag2", series, status=f"{N} steps"))
    assert fresh.warnings == []
