"""One control step of a group's lanes (`runner._closed_loop`), in phases over the lanes: what
the joints' drivers report (`sense_lane`), the cases that break their run (`check_lanes`), then
the switches, the controllers, the motors' drives and the figures (`control_lanes`).

Each phase runs over every lane before the next begins, so that a phase's work for one lane is
next to the same work for the other lanes (the controllers of one kind one after the other,
limb by limb). A lane's numbers are those of its case alone: the phases only reorder work
between lanes, never within one.

`seen` (4, 3, L) holds what `sense_lane` found for each limb and lane: the errors the
controllers see (e [rad], de/dt [rad/s]) and the true ones (`SEEN_*`).

The phases allocate nothing: they are compiled without reference counting of the array views
they take (`plant.HOT_KERNEL_OPTIONS`), which would cost atomic operations per lane and limb.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from maryland_sim.loop.lab import actuate_motor, sense_joint
from maryland_sim.loop.lanes import refill
from maryland_sim.loop.step import (
    FAIL_NONE,
    accumulate_figures,
    apply_switch,
    first_violation,
    limb_step,
    limb_step_shared,
    tracking_error,
)
from maryland_sim.model.plant import HOT_KERNEL_OPTIONS

SEEN_E, SEEN_ED, SEEN_E_TRUE, SEEN_ED_TRUE = range(4)


@njit(cache=True, error_model='numpy')
def new_seen(lanes):
    """`seen` of `lanes` lanes (see the module)."""
    return np.zeros((4, 3, lanes))


@njit(**HOT_KERNEL_OPTIONS)
def sense_lane(lab_lane, c, k, X, theta_ref, thetadot_ref, lab, noise, T, seen):
    """Lane c's joints at step k as their drivers report them (`lab.sense_joint`, the measured
    angle and velocity kept for the next step): into seen[:, :, c] the errors the controllers
    see and the true errors (rad, rad/s)."""
    angle, rate = lab_lane[0], lab_lane[1]
    for i in range(3):
        draw = noise[i, k] if noise.shape[1] > 0 else 0.0
        angle[i, c], rate[i, c] = sense_joint(X[i, c], X[3 + i, c], draw, lab, T, angle[i, c],
                                              rate[i, c], k == 0)
        seen[SEEN_E, i, c], seen[SEEN_ED, i, c] = tracking_error(
            theta_ref[k, i], thetadot_ref[k, i], angle[i, c], rate[i, c])
        seen[SEEN_E_TRUE, i, c], seen[SEEN_ED_TRUE, i, c] = tracking_error(
            theta_ref[k, i], thetadot_ref[k, i], X[i, c], X[3 + i, c])


@njit(**HOT_KERNEL_OPTIONS)
def check_lanes(lane, lab_lane, live, upcoming, groups, x0, batch, fail_step, fail_limb,
                fail_code, n, e_bound, theta_ref, thetadot_ref, lab, noise, T, seen, e, ed):
    """Stop each of the `live` lanes' cases whose sensed error breaks the run at its step
    (`first_violation`: that step counts for no limb) and refill its lane: a new case is sensed
    at its first step (and checked in turn), the group's last lane moves in with what it
    sensed. e, ed (3,) are scratch. Returns (live, upcoming)."""
    X, case, k_lane = lane[0], lane[5], lane[6]
    c = 0
    while c < live:
        for i in range(3):
            e[i] = seen[SEEN_E, i, c]
            ed[i] = seen[SEEN_ED, i, c]
        code, limb = first_violation(e, ed, e_bound)
        if code == FAIL_NONE:
            c += 1
            continue
        b = case[c]
        fail_step[b] = k_lane[c]
        fail_limb[b] = limb
        fail_code[b] = code
        before = upcoming
        live, upcoming = refill(lane, lab_lane, c, live, upcoming, groups, x0, batch, fail_step,
                                n)
        if c < live:
            if upcoming != before:      # a new case, at its first step
                sense_lane(lab_lane, c, k_lane[c], X, theta_ref, thetadot_ref, lab, noise, T,
                           seen)
            else:                       # the last lane (index `live` now) moved into lane c
                for j in range(4):
                    for i in range(3):
                        seen[j, i, c] = seen[j, i, live]
    return live, upcoming


@njit(**HOT_KERNEL_OPTIONS)
def control_lanes(lane, lab_lane, live, seen, T, v_max, lab, u_hold, state, scratch, sw_step,
                  sw_kind, sw_gains, sw_table, tables, acc, head_steps, acc_head, record, out_e,
                  out_edot, out_u, out_sat, out_theta, out_kind, out_epoch, t_lane):
    """The `live` lanes' controllers at their steps k, given what they see (`seen`): the
    switches due at k, then limb by limb every lane's command through the delay and the PWM
    (`lab.actuate_motor`), the voltage applied into U, the figures accumulated on the true
    errors with the applied voltage and the controller's own saturation flag of step k (its
    output clipped at +/- V_max), and (`record`) the step written to the out_* series of its
    case (the true errors, the applied voltage, the flag); t_lane gets each lane's t_k [s].
    A controller with fuzzy tables reads the batch's shared copy of them (`tables`, the row
    the lane's `tab` names: the same numbers as its own). At step `head_steps` a case's figures
    sums so far (those of its first head_steps steps) are copied into acc_head."""
    X, U, case, k_lane = lane[0], lane[1], lane[5], lane[6]
    kind, g, epoch, nxt, tab = lane[7], lane[8], lane[9], lane[10], lane[11]
    line, head, u_out = lab_lane[2], lab_lane[3], lab_lane[4]
    W = sw_step.shape[2]
    for c in range(live):
        b = case[c]
        k = k_lane[c]
        t_lane[c] = k * T
        for i in range(3):
            while nxt[c, i] < W and sw_step[b, i, nxt[c, i]] == k:
                j = nxt[c, i]
                kind[c, i] = apply_switch(kind[c, i], g[c, i], state[b, i], scratch,
                                          sw_kind[b, i, j], sw_gains[b, i, j], True,
                                          seen[SEEN_E, i, c], seen[SEEN_ED, i, c], T, v_max,
                                          u_out[i, c])
                for q in range(g.shape[2]):
                    g[c, i, q] = sw_gains[b, i, j, q]
                tab[c, i] = sw_table[b, i, j]
                epoch[c, i] += 1
                nxt[c, i] += 1
    for i in range(3):
        for c in range(live):
            b = case[c]
            k = k_lane[c]
            t = tab[c, i]
            if t >= 0:
                command, sat = limb_step_shared(kind[c, i], g[c, i], state[b, i],
                                                seen[SEEN_E, i, c], seen[SEEN_ED, i, c], T,
                                                v_max, tables[t], 0)
            else:
                command, sat = limb_step(kind[c, i], g[c, i], state[b, i], seen[SEEN_E, i, c],
                                         seen[SEEN_ED, i, c], T, v_max)
            ui, head[c, i] = actuate_motor(line[c, i], head[c, i], command, v_max, lab)
            e_true = seen[SEEN_E_TRUE, i, c]
            if k == head_steps:
                for q in range(acc.shape[2]):
                    acc_head[b, i, q] = acc[b, i, q]
            accumulate_figures(acc[b, i], t_lane[c], e_true, ui, sat, u_hold[k, i], U[i, c])
            U[i, c] = ui
            u_out[i, c] = command
            if record:
                out_e[b, k, i] = e_true
                out_edot[b, k, i] = seen[SEEN_ED_TRUE, i, c]
                out_u[b, k, i] = ui
                out_sat[b, k, i] = sat
                out_theta[b, k, i] = X[i, c]
                out_kind[b, k, i] = kind[c, i]
                out_epoch[b, k, i] = epoch[c, i]
