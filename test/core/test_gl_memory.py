"""Grunwald-Letnikov full memory (gl_memory 0, the default): every sample since t = 0."""

import dataclasses

import pytest

from maryland_control.controllers import gains_vector, resolve_memory
from maryland_control.gains import ControllersConfig, FOPIDGains
from maryland_sim.base.config import Rig, Run
from maryland_sim.loop.runner import Case, Runner


def _config(**fractional):
    base = ControllersConfig()
    fo = dataclasses.replace(base.options.fractional, method="grunwald_letnikov", **fractional)
    return dataclasses.replace(base, options=dataclasses.replace(base.options, fractional=fo))


def test_full_memory_is_the_default_and_sized_from_the_run():
    opts = _config().options
    assert opts.fractional.gl_memory == 0
    assert resolve_memory(opts, 30000).fractional.gl_memory == 29999
    assert resolve_memory(_config(gl_memory=1000).options, 30000).fractional.gl_memory == 1000
    with pytest.raises(ValueError, match=r"gl_memory 0 \(full memory\) needs the run's length"):
        gains_vector(FOPIDGains(), opts, 1e-3)


def test_full_memory_equals_an_explicit_memory_of_every_past_sample():
    run = dataclasses.replace(Run(), duration=1.0)
    runner = Runner(Rig(), run)
    full, explicit = runner.simulate([Case(("fopid",) * 3, _config()),
                                      Case(("fopid",) * 3, _config(gl_memory=run.steps - 1))],
                                     record=False)
    assert full.totals[1] == explicit.totals[1]


def test_full_memory_agrees_with_oustaloup_where_short_memory_did_not():
    """The paper's 30 s run, FOPID: Oustaloup 1.30 rad^2; GL full memory within 1 % of it; the
    old 1 s short memory (1000 samples) 8x off."""
    runner = Runner(Rig(), Run())
    oustaloup, full, short = runner.simulate(
        [Case(("fopid",) * 3), Case(("fopid",) * 3, _config()),
         Case(("fopid",) * 3, _config(gl_memory=1000))], record=False)
    sse = oustaloup.totals[1].sse_rad2
    assert sse == pytest.approx(1.3026, abs=1e-3)
    assert full.totals[1].sse_rad2 == pytest.approx(sse, rel=0.01)
    assert short.totals[1].sse_rad2 > 7 * sse
