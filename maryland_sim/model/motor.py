"""One joint's motor and friction torques and one armature's current rate (MODEL.md sections 3
and "The lab rig"): the formulas `plant.derivative_lanes` applies lane by lane.

Joint torque   tau = N Kt i - N^2 Bm thetadot - tau_f + tau_d                [N m]
Coulomb        tau_f = F_c tanh(thetadot / v_s)                                [N m]
Armature       L di/dt = u - R i - Kb N thetadot                              [V]

The Coulomb friction is smooth (v_s small against the joint speeds of a move) so that RK4
integrates it; F_c = 0 subtracts an exact 0 and leaves the other terms' bits as they were.
"""

from __future__ import annotations

import math

from numba import njit

from maryland_sim.base.config import P_BM, P_FC, P_KB, P_KT, P_L, P_N, P_R, P_VS

# as `plant.HOT_KERNEL_OPTIONS`, inlined into the plant's loops over the lanes
_INLINE = dict(cache=True, error_model='numpy', _nrt=False, inline='always')


@njit(**_INLINE)
def motor_constants(q):
    """(N, Kt, Bm, R, L, Kb, F_c, v_s) of the parameter tuple q (`Rig.vector()` as a tuple)."""
    return q[P_N], q[P_KT], q[P_BM], q[P_R], q[P_L], q[P_KB], q[P_FC], q[P_VS]


@njit(**_INLINE)
def joint_torque(N, Kt, Bm, current, rate, friction, tau_d):
    """tau = N Kt i - N^2 Bm thetadot - tau_f + tau_d [N m] of one joint; `friction` is its
    Coulomb torque tau_f (`coulomb_torque`)."""
    return N * Kt * current - N * N * Bm * rate - friction + tau_d


#: |x| from which tanh(x) is +/- 1.0 exactly: 1 - tanh(22) = 1.6e-19 is far below half the
#: spacing of the doubles below 1 (1.1e-16), and libm's tanh returns +/- 1 there by a branch of
#: its own (fdlibm's, which glibc's and musl's follow).
TANH_SATURATED = 22.0


@njit(**_INLINE)
def coulomb_torque(F_c, v_s, rate):
    """tau_f = F_c tanh(thetadot / v_s) [N m] of one joint at speed `rate` [rad/s] (0 when F_c
    is 0). Where tanh is +/- 1 (|thetadot / v_s| >= TANH_SATURATED: most of a move, v_s being
    small) it is +/- F_c without the libm call: the same bits, and most of the lab plant's
    libm calls saved."""
    if F_c == 0.0:
        return 0.0
    x = rate / v_s
    if x >= TANH_SATURATED:
        return F_c
    if x <= -TANH_SATURATED:
        return -F_c
    return F_c * math.tanh(x)


@njit(**_INLINE)
def current_rate(R, L, Kb, N, u, current, rate):
    """di/dt [A/s] of one motor: (u - R i - Kb N thetadot) / L."""
    return (u - R * current - Kb * N * rate) / L
