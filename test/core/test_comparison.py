"""The paper's comparison: tables, files and plots; an unstable controller is named, not
numbered."""

import dataclasses
import json

import pytest

from maryland_control.gains import ControllersConfig, PIDGains
from maryland_sim.base.config import Rig, Run
from maryland_sim.studies.comparison import (
    disturbance_table,
    nominal_table,
    plot_comparison,
    run_comparison,
    write_comparison,
)

SHORT = dataclasses.replace(Run(), duration=1.5)


@pytest.fixture(scope="module")
def comparison():
    # PID made unstable on purpose (pure integral action): it must be reported as such
    gains = dataclasses.replace(ControllersConfig(), pid=PIDGains(kp=0.0, ki=50.0, kd=0.0))
    return run_comparison(Rig(), SHORT, gains, amplitudes=(0.5, 1.0))


def test_tables_name_unstable_runs_and_show_numbers_for_stable_ones(comparison):
    nominal = nominal_table(comparison)
    assert "unstable" in nominal and "PID at A_d = 0 N m went unstable: limb" in nominal
    llfc = comparison.results[("llfc", 0.0)]
    assert llfc.stable and f"{llfc.totals[2].sse_rad2:.4e}" in nominal
    dist = disturbance_table(comparison)
    rows = {line.split()[0]: line.split()[1:] for line in dist.splitlines()
            if line[:1].isdigit()}
    assert set(rows) == {"0.0", "0.5", "1.0"}
    for amplitude, cells in rows.items():
        expected = [f"{comparison.sse(c, float(amplitude), 1):.4e}"
                    for c in ("fopid", "fofp_fopid", "llfc")]
        assert cells == ["unstable"] + expected, (amplitude, cells)
    assert comparison.sse("pid", 0.5, 1) is None


def test_a_limb1_disturbance_moves_limb1_most(comparison):
    for c in ("fopid", "fofp_fopid", "llfc"):
        d1, d2 = (abs(comparison.sse(c, 1.0, limb) - comparison.sse(c, 0.0, limb))
                  for limb in (1, 2))
        assert d1 > d2 > 0.0


def test_files_and_plots(comparison, tmp_path):
    write_comparison(comparison, tmp_path)
    rows = json.loads((tmp_path / "comparison.json").read_text())["rows"]
    assert len(rows) == 4 * 3 * 3
    pid = [r for r in rows if r["controller"] == "pid"]
    assert all(not r["stable"] and r["sse_rad2"] is None and "limb" in r["failure"] for r in pid)
    assert (tmp_path / "comparison.csv").read_text().count("\n") == len(rows) + 1
    pngs = plot_comparison(comparison, tmp_path)
    assert {p.name for p in pngs} == {"tracking.png", "joint_errors.png", "voltages.png",
                                      "sse_vs_disturbance.png"}
    assert all(p.stat().st_size > 10_000 for p in pngs)
