"""The settling window's head from the one run (`Runner.simulate(head_steps=...)`): the figures
of a run's first steps, handed over by the whole run, are those of the run cut there (same
machine, same run: to the bit), and `simulate_with_window` takes them only where the head run
is the whole run's start."""

import dataclasses

import pytest

from maryland_control.gains import ControllersConfig, PIDGains
from maryland_sim.base.config import load_controllers, load_rig, load_run
from maryland_sim.loop.runner import Case, Runner
from maryland_sim.studies.tuning import window
from maryland_sim.studies.tuning.window import head_run, is_head_of, simulate_with_window

NAMES = ("pid", "fopid", "fofp_fopid", "llfc")
SETTLING = 0.32    # s: 320 steps of the 2 s run
DURATION = 2.0


def _cases():
    """The four controllers, one with a disturbance, and two PIDs that stop at the error
    bound: one before the window's end, one after it."""
    wild = dataclasses.replace(ControllersConfig(), pid=PIDGains(kp=0.15, ki=50.0, kd=0.04))
    wilder = dataclasses.replace(ControllersConfig(), pid=PIDGains(kp=0.0, ki=50.0, kd=0.0))
    cases = [Case((c, c, c), disturbance_amplitude=0.3 * (c == "llfc")) for c in NAMES]
    return cases + [Case(("pid",) * 3, wild), Case(("pid",) * 3, wilder)]


@pytest.mark.parametrize("profile", ["ideal", "lab"])
def test_the_head_figures_of_the_whole_run_are_the_head_runs_to_the_bit(profile):
    rig, base = load_rig(profile=profile), load_controllers()
    run = dataclasses.replace(load_run(), duration=DURATION)
    whole, head = Runner(rig, run, base), Runner(rig, head_run(run, SETTLING), base)
    n_s = head.run.steps
    got = whole.simulate(_cases(), record=False, head_steps=n_s)
    want = head.simulate(_cases(), record=False)
    stopped = 0
    for g, w in zip(got, want):
        if g.stable or (g.failure_time or 0.0) > SETTLING:
            assert w.stable and g.head_totals == w.totals
        else:
            stopped += 1
            assert g.head_totals is None and not w.stable
    # one stops before the window's end; on the ideal rig another after it
    assert stopped >= 1 and sum(not g.stable for g in got) >= (2 if profile == "ideal" else 1)
    assert is_head_of(head, whole)


def test_simulate_with_window_gives_the_two_run_numbers_from_one_run(monkeypatch):
    rig, base = load_rig(profile="lab"), load_controllers()
    run = dataclasses.replace(load_run(), duration=DURATION)
    whole, head = Runner(rig, run, base), Runner(rig, head_run(run, SETTLING), base)
    one = simulate_with_window(whole, head, _cases())
    monkeypatch.setattr(window, "is_head_of", lambda h, r: False)
    two = simulate_with_window(whole, head, _cases())
    assert [(r.totals, s) for r, s in one] == [(r.totals, s) for r, s in two]
    assert sum(s is not None for _, s in one) == sum(r.stable for r, _ in one) == 4


def test_a_head_run_of_another_reference_or_rig_is_not_the_whole_runs_start():
    rig, base = load_rig(), load_controllers()
    run = dataclasses.replace(load_run(), duration=DURATION)
    whole = Runner(rig, run, base)
    other = dataclasses.replace(run, reference=dataclasses.replace(run.reference,
                                                                   amplitude=0.03))
    assert not is_head_of(Runner(rig, head_run(other, SETTLING), base), whole)
    assert not is_head_of(Runner(load_rig(profile="lab"), head_run(run, SETTLING), base), whole)
    assert not is_head_of(Runner(rig, run, base), whole)          # not shorter
    with pytest.raises(ValueError, match="head_steps must be in 0..1999"):
        whole.simulate(_cases()[:1], record=False, head_steps=2000)
