"""What the simulator holds of one limb's commands: the voltage held over the step, where it
came from, and the counts of what went wrong (`LimbInbox`)."""

from __future__ import annotations

from dataclasses import dataclass

#: How a voltage held over a step came (maryland_msgs/AppliedCommands' constants, which the
#: node tests check these against): the command answering the step, an older command held
#: (free-running), or the 0 V fallback (free-running: none within command_timeout).
SOURCE_COMMAND, SOURCE_HELD, SOURCE_FALLBACK = 0, 1, 2


@dataclass
class LimbInbox:
    """One limb's commands as the simulator holds them (voltages in V, steps as indices k)."""

    voltage: float = 0.0            # held over the current step
    previous_voltage: float = 0.0   # lockstep: held over the step before
    source: int = SOURCE_FALLBACK   # how `voltage` came (SOURCE_*)
    source_gid: bytes = b""         # publisher gid of the command held ('' for the fallback)
    source_step: int = 0            # the step that command answers
    have: bool = False              # lockstep: the command of step k is in
    answered: bool = False          # a valid command ever came (else: still starting)
    rejected: int = 0               # commands rejected (a command fault, a step ahead)
    rejected_now: str | None = None  # lockstep: why step k's command was rejected
    other_step: int | None = None   # lockstep: a step other than k that was answered
    ahead: tuple[int, bytes] | None = None  # lockstep: (step, publisher gid) of the last
    #                                         command of this step stamped beyond it
    clipped: int = 0                # commands beyond +/- V_max (applied clipped)
    last_command_wall: float = 0.0  # monotonic wall time [s] of the newest command taken
    last_command_step: int = -1     # free-running: the step of the newest command taken
    fresh: bool = False             # free-running: the command of step k came before tick k+1

    def next_step(self) -> None:
        """Forget what belonged to the step just integrated."""
        self.have = False
        self.rejected_now = None
        self.other_step = None
        self.ahead = None
