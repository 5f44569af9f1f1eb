"""How tables and plots show the rig's controllers: a label and a colour per registry name
(`maryland_control.registry.NAMES`).

The bag plots (`bags.analysis.plots`) and the study's tables and figures (`studies.comparison`)
read them here; the gains and the registry carry no presentation.
"""

from __future__ import annotations

#: {controller name: label} as tables and plots call the rig's controllers.
LABELS: dict[str, str] = {"pid": "PID", "fopid": "FOPID", "fofp_fopid": "FOFP-FOPID",
                          "llfc": "LLFC"}
#: {controller name: matplotlib colour} of each of the rig's controllers in every plot.
COLOURS: dict[str, str] = {"pid": "#1f77b4", "fopid": "#ff7f0e", "fofp_fopid": "#2ca02c",
                           "llfc": "#d62728"}
#: The colour of a controller from outside the rig.
OTHER_COLOUR = "#7f7f7f"


def label(name: str) -> str:
    """How tables and plots call a controller (its name when it is not one of the rig's)."""
    return LABELS.get(name, name)


def colour(name: str, other: str = OTHER_COLOUR) -> str:
    """A controller's plot colour (`other` for a controller from outside the rig)."""
    return COLOURS.get(name, other)
