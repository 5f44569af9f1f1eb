"""The controller registry: one entry per controller, and every list of names is its own."""

import dataclasses

import pytest

from maryland_control import controllers as C
from maryland_control.gains import GAINS_CLASSES, ControllersConfig
from maryland_control.registry import NAMES, REGISTRY, controller_spec
from maryland_sim.bags.plot_style import COLOURS, LABELS, colour, label
from maryland_sim.base.node_config import CONTROLLER_TYPES
from maryland_sim.studies.comparison import CONTROLLER_ORDER
from maryland_sim.studies.tuning import CONTROLLERS as TUNABLE


def test_every_list_of_controller_names_is_the_registrys():
    assert NAMES == ("pid", "fopid", "fofp_fopid", "llfc")
    sections = tuple(f.name for f in dataclasses.fields(ControllersConfig) if f.name != "options")
    for names in (sections, tuple(GAINS_CLASSES), C.KIND_NAMES, tuple(C.CONTROLLERS),
                  CONTROLLER_TYPES, CONTROLLER_ORDER, TUNABLE):
        assert tuple(names) == NAMES


def test_an_entry_joins_the_gains_the_kernel_and_the_class():
    for code, (name, spec) in enumerate(REGISTRY.items()):
        assert spec.kind == code == C.kind_code(name)
        assert spec.gains is GAINS_CLASSES[name] and spec.controller.GAINS is spec.gains
        assert spec.controller.KIND == code
    assert tuple(LABELS) == tuple(COLOURS) == NAMES        # the plots know every controller
    assert [label(n) for n in NAMES] == ["PID", "FOPID", "FOFP-FOPID", "LLFC"]
    assert len({colour(n) for n in NAMES}) == 4
    assert label("outside_pid") == "outside_pid" and colour("outside_pid") == "#7f7f7f"


def test_an_unknown_name_says_what_is_allowed():
    with pytest.raises(ValueError) as err:
        controller_spec("lqr")
    assert str(err.value) == "'lqr' is not a controller; allowed: pid, fopid, fofp_fopid, llfc"


def test_the_figures_registry_is_the_figures_fields():
    from maryland_sim.loop.metrics import FIGURES, Figures
    from maryland_sim.studies.tuning.objectives import OBJECTIVE_FIELDS

    names = tuple(f.name for f in dataclasses.fields(Figures))
    assert tuple(FIGURES) == names and names[:2] == ("sse_rad2", "sse_deg2")
    assert FIGURES["effort_above_hold"] == "V^2" and FIGURES["saturated_time"] == "s"
    assert OBJECTIVE_FIELDS == tuple(n for n in names if n != "steps")
