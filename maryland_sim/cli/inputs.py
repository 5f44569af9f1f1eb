"""What every `maryland` subcommand shares: where the rig, run and gains come from.

Every subcommand reads the same `config/*.yaml` files as the nodes; a bad value ends in a
ConfigError naming the file and the key, which `maryland` prints as one line (exit 2).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from maryland_sim.base.config import CONFIG_DIR, ConfigError

EXIT_BAD_INPUT = 2


def add_config_options(p: argparse.ArgumentParser) -> None:
    """The options every offline tool shares: where the rig, run and gains come from."""
    p.add_argument("--rig", type=Path, default=CONFIG_DIR / "rig.yaml",
                   help="rig parameters (default: %(default)s)")
    p.add_argument("--profile", metavar="NAME|FILE",
                   help="a profile laid over --rig: 'ideal' (every non-ideal effect off, the "
                        "paper's rig), 'lab' (encoder, velocity filter, delay, PWM, Coulomb "
                        "friction) or a parameter file (default: --rig as it is)")
    p.add_argument("--run", type=Path, default=CONFIG_DIR / "run.yaml",
                   help="run description: period, duration, reference, disturbance "
                        "(default: %(default)s)")
    p.add_argument("--controllers", type=Path, default=CONFIG_DIR / "controllers.yaml",
                   help="controller gains and options (default: %(default)s)")
    p.add_argument("--gains", type=Path, action="append", default=[],
                   help="gains file laid over --controllers, e.g. one written by `maryland tune` "
                        "(repeatable)")
    p.add_argument("--duration", type=float, help="override the run's duration [s]")


def load_inputs(args):
    """(rig, run, controllers config) from the shared options."""
    import dataclasses

    from maryland_sim.base.config import check_sampling, load_controllers, load_rig, load_run

    rig = load_rig(args.rig, getattr(args, "profile", None))
    run = load_run(args.run)
    if getattr(args, "duration", None) is not None:
        if not (math.isfinite(args.duration) and args.duration > 0):
            raise ConfigError(f"--duration: expected a positive, finite number of seconds, "
                              f"got {args.duration}")
        run = dataclasses.replace(run, duration=float(args.duration))
    check_sampling(rig, run)
    gains = load_controllers(args.controllers, overlays=args.gains)
    return rig, run, gains


def check_controller_names(option: str, names) -> None:
    """Reject names that are not registered controllers, naming the allowed ones."""
    from maryland_control.registry import NAMES
    for name in names:
        if name not in NAMES:
            raise ConfigError(f"{option}: {name!r} is not a controller; allowed: "
                              + ", ".join(NAMES))


def positive_int(text: str) -> int:
    """argparse type: an integer >= 1."""
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return v


def positive_float(text: str) -> float:
    """argparse type: a finite number > 0."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}") from None
    if not (v > 0 and math.isfinite(v)):
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return v
