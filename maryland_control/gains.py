"""Gains and options of the four controllers: loading `config/controllers.yaml` and the tables
the controller node declares.

Units: every controller works on the joint error in **degrees** (MODEL.md section 6) and outputs
volts, so a proportional gain is in V/deg, an integral gain in V/(deg s), and so on. The
dataclasses (one declaration per gain, with its unit and validity range) are in
`maryland_sim.base.controller_config`, re-exported here.

The ROS controller node declares one parameter per entry of `parameter_table()` (``pid.kp``,
``llfc.ku``, ``options.fuzzy.inference``, ...) and rebuilds the configuration from their values
with `from_parameters()`, which validates exactly as the YAML loader does.  A file that sets only
some sections or keys (e.g. a tuned ``llfc: {k1: .., k2: .., ku: ..}``) loads, the rest being the
defaults.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, Iterable, Mapping

import yaml

from maryland_sim.base.config import CONFIG_DIR, build_controllers, read_parameters
from maryland_sim.base.controller_config import (GAIN_MAX, GAINS_CLASSES, ORDER_HIGH,  # noqa: F401
                                                 ORDER_LOW, SECTIONS, ControllerOptions,
                                                 ControllersConfig, FOFPFOPIDGains, FOPIDGains,
                                                 FractionalOptions, FuzzyOptions, Gains, LLFCGains,
                                                 PIDGains, check_options)
from maryland_sim.base.schema import ConfigError, flatten


def load_controllers(path: str | Path | None = None, overlays: Iterable[str | Path] | None = (),
                     ignore: Iterable[str] = ()) -> ControllersConfig:
    """Load gains and options from a YAML file (default `config/controllers.yaml`).

    `overlays`: further files (e.g. tuned gains) applied on top in order, each key overriding
    the same key before it; every file is checked on its own (`read_parameters`: any parameter
    of the rig may sit beside the gains, an unknown one is an error), so errors name the file.
    Names in `ignore` are dropped before the check.
    """
    path = CONFIG_DIR / "controllers.yaml" if path is None else Path(path)
    paths = [path] + [Path(p) for p in (overlays or ())]
    merged: dict = {}
    for p in paths:
        flat = {k: v for k, v in read_parameters(p, ignore=tuple(ignore)).items()
                if k.split(".")[0] in SECTIONS}
        try:
            build_controllers(flat)
        except ConfigError as exc:
            raise ConfigError(f"{p}: {exc}") from None
        merged.update(flat)
    try:
        return build_controllers(merged)
    except ConfigError as exc:  # a cross-field check failing only on the combination
        raise ConfigError(f"{' + '.join(map(str, paths))}: {exc}") from None


def parameter_table(config: ControllersConfig | None = None) -> dict[str, tuple[Any, Mapping]]:
    """{dotted ROS parameter name: (value, metadata)} for every field, e.g. ``'pid.kp'``."""
    config = ControllersConfig() if config is None else config
    out: dict[str, tuple[Any, Mapping]] = {}
    for name in SECTIONS:
        out.update(flatten(getattr(config, name), name))
    return out


def from_parameters(values: Mapping[str, Any],
                    base: ControllersConfig | None = None) -> ControllersConfig:
    """ControllersConfig from dotted parameter values over `base` (default: the defaults).

    Names outside the five sections (a node's own parameters) are ignored; an unknown name
    inside a section, a wrong type or an out-of-range value raises ConfigError naming it.
    """
    base = ControllersConfig() if base is None else base
    flat = {k: v for k, (v, _) in parameter_table(base).items()}
    flat.update({k: v for k, v in values.items() if k.split(".")[0] in SECTIONS})
    return build_controllers(flat)


def gains_yaml(sections: Mapping[str, Any], header: str = "") -> str:
    """ROS 2 parameter-file text for some sections, e.g. ``{'llfc': LLFCGains(...)}``.

    The result loads with `load_controllers` and with ``--ros-args --params-file``.
    """
    body = {}
    for name, obj in sections.items():
        if name not in SECTIONS:
            raise ValueError(f"unknown section {name!r}; expected one of {', '.join(SECTIONS)}")
        is_instance = dataclasses.is_dataclass(obj) and not isinstance(obj, type)
        body[name] = dataclasses.asdict(obj) if is_instance else dict(obj)
    text = yaml.safe_dump({"/**": {"ros__parameters": body}}, sort_keys=False,
                          default_flow_style=False)
    if header:
        text = "".join(f"# {line}\n" for line in header.splitlines()) + text
    return text
