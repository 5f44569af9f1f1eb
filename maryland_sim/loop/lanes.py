"""What the closed loop keeps per lane (`runner._closed_loop`): a lane's case, its plant state,
controllers and lab-rig memories, and the bookkeeping of lanes whose case ends (refilled with
the group's next case, or closed up so that the cases in hand fill the first lanes).

The lane tuple (`new_lanes`) holds the plant state X (9, L), the voltage applied U (3, L) [V],
the disturbance, the case index and step, its controllers' kinds, gains, switch epochs, next
switches and shared fuzzy tables. The batch tuple (`runner._closed_loop`'s `batch`) holds what
a case starts with: (kinds (B, 3), gains (B, 3, G), table_of (B, 3): the row of the shared
fuzzy tables each gains vector reads, -1 for none; dist_amp, dist_freq, dist_limb (B,)). The
lab tuple (`new_lab_lanes`) holds what the sensing and actuation remember (`loop.lab`): the
measured angle and the velocity estimate of the step before, the delay lines of the commands
with their heads, and the controller's last output.

The bookkeeping allocates nothing (explicit loops, no slice copies): it is compiled without
reference counting (`plant.HOT_KERNEL_OPTIONS`), as it runs every step.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from maryland_sim.loop.step import FAIL_NOT_FINITE
from maryland_sim.model.plant import HOT_KERNEL_OPTIONS, STEP_OK


@njit(cache=True, error_model='numpy')
def new_lab_lanes(lanes, delay):
    """The lab memories of `lanes` lanes with a delay of `delay` samples (see the module)."""
    return (np.zeros((3, lanes)), np.zeros((3, lanes)), np.zeros((lanes, 3, delay)),
            np.zeros((lanes, 3), dtype=np.int64), np.zeros((3, lanes)))


@njit(**HOT_KERNEL_OPTIONS)
def start_lab_lane(lab_lane, c):
    """Lane c's lab memories at a case's start: no command yet (the motor unpowered)."""
    angle, rate, line, head, u_out = lab_lane
    for i in range(3):
        angle[i, c] = 0.0
        rate[i, c] = 0.0
        head[c, i] = 0
        u_out[i, c] = 0.0
        for j in range(line.shape[2]):
            line[c, i, j] = 0.0


@njit(**HOT_KERNEL_OPTIONS)
def move_lab_lane(lab_lane, c, last):
    """Lane `last`'s lab memories into lane c."""
    angle, rate, line, head, u_out = lab_lane
    for i in range(3):
        angle[i, c] = angle[i, last]
        rate[i, c] = rate[i, last]
        head[c, i] = head[last, i]
        u_out[i, c] = u_out[i, last]
        for j in range(line.shape[2]):
            line[c, i, j] = line[last, i, j]


@njit(**HOT_KERNEL_OPTIONS)
def settle_lanes(lane, lab_lane, live, upcoming, status, XN, groups, x0, batch, fail_step,
                 fail_limb, fail_code, n):
    """After a plant step of the `live` lanes: each lane's outcome (its new state XN, a failure
    recorded, or its run done), then the ended lanes refilled or closed up. Returns
    (live, upcoming)."""
    X, case, k_lane = lane[0], lane[5], lane[6]
    ended = 0
    for c in range(live):
        b = case[c]
        if status[c] != STEP_OK:
            fail_step[b] = k_lane[c] + 1
            fail_limb[b] = 0
            fail_code[b] = FAIL_NOT_FINITE
            case[c] = -1
            ended += 1
            continue
        for j in range(9):
            X[j, c] = XN[j, c]
        k_lane[c] += 1
        if k_lane[c] == n:
            case[c] = -1
            ended += 1
    c = 0
    while ended > 0 and c < live:
        if case[c] < 0:
            ended -= 1
            live, upcoming = refill(lane, lab_lane, c, live, upcoming, groups, x0, batch,
                                    fail_step, n)
            # lane c holds a new case, or the last lane (already settled), or nothing
        else:
            c += 1
    return live, upcoming


@njit(cache=True, error_model='numpy')
def new_lanes(lanes, gains_size, x0):
    """What the closed loop keeps per lane, as a tuple: the plant state X (9, L) and the command
    U (3, L) [V], the disturbance (amplitude [N m], frequency [Hz], limb), and the case index
    (-1: none), its step k, its controllers' kinds, gains, switch epochs, next switches and the
    rows of their shared fuzzy tables."""
    X = np.empty((9, lanes))
    for c in range(lanes):
        X[:, c] = x0
    return (X, np.zeros((3, lanes)), np.zeros(lanes), np.zeros(lanes),
            np.zeros(lanes, dtype=np.int64), np.full(lanes, -1, dtype=np.int64),
            np.zeros(lanes, dtype=np.int64), np.zeros((lanes, 3), dtype=np.int64),
            np.zeros((lanes, 3, gains_size)), np.zeros((lanes, 3), dtype=np.int64),
            np.zeros((lanes, 3), dtype=np.int64), np.full((lanes, 3), -1, dtype=np.int64))


@njit(**HOT_KERNEL_OPTIONS)
def start_case(lane, lab_lane, c, b, x0, batch, fail_step, n):
    """Lane c takes case b at its first step: at rest at x0, no command yet, its controllers."""
    X, U, amp, freq, dlimb, case, k, kind, g, epoch, nxt, tab = lane
    kinds, gains, table_of, dist_amp, dist_freq, dist_limb = batch
    case[c] = b
    k[c] = 0
    for j in range(X.shape[0]):
        X[j, c] = x0[j]
    for i in range(3):
        U[i, c] = 0.0
        kind[c, i] = kinds[b, i]
        tab[c, i] = table_of[b, i]
        epoch[c, i] = 0
        nxt[c, i] = 0
        for q in range(g.shape[2]):
            g[c, i, q] = gains[b, i, q]
    amp[c], freq[c], dlimb[c] = dist_amp[b], dist_freq[b], dist_limb[b]
    fail_step[b] = n
    start_lab_lane(lab_lane, c)


@njit(**HOT_KERNEL_OPTIONS)
def refill(lane, lab_lane, c, live, upcoming, groups, x0, batch, fail_step, n):
    """Lane c's case has ended: it takes the group's next case (`upcoming`), or, none being
    left, the last live lane moves into it. Returns (live, upcoming)."""
    if upcoming < batch[0].shape[0]:
        start_case(lane, lab_lane, c, upcoming, x0, batch, fail_step, n)
        return live, upcoming + groups
    last = live - 1
    X, U, amp, freq, dlimb, case, k, kind, g, epoch, nxt, tab = lane
    if c != last:
        for j in range(X.shape[0]):
            X[j, c] = X[j, last]
        amp[c], freq[c], dlimb[c] = amp[last], freq[last], dlimb[last]
        case[c], k[c] = case[last], k[last]
        for i in range(3):
            U[i, c] = U[i, last]
            kind[c, i] = kind[last, i]
            tab[c, i] = tab[last, i]
            epoch[c, i] = epoch[last, i]
            nxt[c, i] = nxt[last, i]
            for q in range(g.shape[2]):
                g[c, i, q] = g[last, i, q]
        move_lab_lane(lab_lane, c, last)
    case[last] = -1
    return last, upcoming
