"""The closed-loop runner: the whole rig without DDS, step for step the lockstep sequence.

At step k (t_k = k T) the controller of limb i sees e_i(t_k) = theta_ref,i(t_k) - theta_i(t_k) and
de_i(t_k) from the state's velocity and the reference rate; its voltage is held over
[t_k, t_k+1] while the plant integrates (DESIGN.md, "Lockstep"). Every part of the step (error,
error bound, switch, controller update, saturation flag, figures) is a kernel of `loop.step` that
the ROS 2 graph's nodes call too, with the same compiled plant, so the two give the same numbers.

Many independent cases (controllers, gains, disturbances, switch schedules) advance together in
one compiled loop (`simulate`); a single run is a batch of one. Cases run in parallel over the
machine's cores.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numba
import numpy as np
from numba import njit, prange

from maryland_control.controllers import (
    G_STATE_SIZE,
    KIND_NAMES,
    controller_activate,
    gains_vector,
    kind_code,
)
from maryland_control.gains import ControllersConfig
from maryland_sim.base.config import P_KT, P_N, P_R, P_VMAX, Rig, Run
from maryland_sim.loop.metrics import Figures, LimbSeries, figures_from_accumulator, limb_report
from maryland_sim.loop.step import (
    ACC_SIZE,
    FAIL_NONE,
    FAIL_NOT_FINITE,
    accumulate_figures,
    apply_switch,
    failure_message,
    first_violation,
    limb_step,
    tracking_error,
)
from maryland_sim.model.dynamics import static_torques_rows
from maryland_sim.model.joint_path import (
    JointPath,
    followed_reference,
    moved_along,
    moved_to_target,
)
from maryland_sim.model.kinematics import (  # noqa: F401  (platform_positions: re-exported)
    inverse_kinematics,
    platform_positions,
)
from maryland_sim.model.plant import LANES, STEP_OK, lane_scratch, step_lanes
from maryland_sim.model.references import check_workspace, joint_reference_run


@dataclass(frozen=True)
class Switch:
    """Switch `limb` (1-3) to `controller` at control step `step` (applied before that step's
    update).

    `gains` are the new controller's gains; None takes them from the batch's ControllersConfig.
    """

    step: int
    limb: int
    controller: str
    gains: object = None


@dataclass(frozen=True)
class Case:
    """One closed-loop run of a batch: a controller per limb, optional switches, a disturbance."""

    controllers: tuple = ("llfc", "llfc", "llfc")
    gains: ControllersConfig | None = None
    switches: tuple = ()
    disturbance_amplitude: float | None = None  # N m; None: the Run's
    disturbance_frequency: float | None = None  # Hz; None: the Run's
    disturbance_limb: int | None = None         # 1-3; None: the Run's
    label: str = ""


@dataclass
class CaseResult:
    """What one case produced: the series (when recorded), figures per limb, and its fate."""

    case: Case
    stable: bool
    failure: str | None                     # "limb 2 at t = 3.141 s: ..." when unstable
    failure_time: float | None
    failure_limb: int | None
    totals: dict[int, Figures]              # per limb, over the steps that ran
    reports: dict[int, dict] = field(default_factory=dict)   # per limb limb_report (recorded only)
    series: dict[int, LimbSeries] = field(default_factory=dict)
    platform: np.ndarray | None = None      # (n, 3) FK of the state at t_k, recorded only
    platform_reference: np.ndarray | None = None


@njit(cache=True, error_model='numpy', parallel=True)
def _closed_loop(p, T, substeps, theta_ref, thetadot_ref, u_hold, x0, e_bound, v_max,
                 kinds, gains, state, sw_step, sw_kind, sw_gains,
                 dist_amp, dist_freq, dist_limb, record,
                 out_e, out_edot, out_u, out_sat, out_theta, out_kind, out_epoch,
                 acc, fail_step, fail_limb, fail_code, groups, lanes):
    """Advance every case of the batch through all steps of the run: the step of `loop.step`.

    The cases are dealt to `groups` groups (g, g + groups, ...), which run on numba's threads.
    A group steps up to `lanes` cases side by side through `plant.step_lanes`, each lane at its
    own step. When a lane's case ends (its run done, or stopped) the lane takes the group's
    next case at once; once none is left, the group's last lane moves into the hole, so that
    the cases in hand always fill the first lanes (what `step_lanes` computes). Each case's
    numbers are those it has on its own.
    """
    n = theta_ref.shape[0]
    for grp in prange(groups):
        lane = _new_lanes(lanes, gains.shape[2], x0)
        X, U, amp, freq, dlimb, case, k_lane, kind, g, epoch, nxt = lane
        XN = np.empty((9, lanes))
        UA = np.empty((3, lanes))
        t_lane = np.zeros(lanes)
        status = np.zeros(lanes, dtype=np.int64)
        scratch = np.empty(state.shape[2])
        e = np.empty(3)
        ed = np.empty(3)
        work = lane_scratch(lanes)
        upcoming = np.int64(grp)      # (a prange index is unsigned: int64 + uint64 is a float)
        live = 0
        while live < lanes and upcoming < kinds.shape[0]:
            _start_case(lane, live, upcoming, x0, kinds, gains, dist_amp, dist_freq, dist_limb,
                        fail_step, n)
            upcoming += groups
            live += 1
        while live > 0:
            # each lane's controllers at its step
            c = 0
            while c < live:
                b = case[c]
                k = k_lane[c]
                for i in range(3):
                    e[i], ed[i] = tracking_error(theta_ref[k, i], thetadot_ref[k, i], X[i, c],
                                                 X[3 + i, c])
                code, limb = first_violation(e, ed, e_bound)
                if code != FAIL_NONE:
                    fail_step[b] = k
                    fail_limb[b] = limb
                    fail_code[b] = code
                    live, upcoming = _refill(lane, c, live, upcoming, groups, x0, kinds, gains,
                                             dist_amp, dist_freq, dist_limb, fail_step, n)
                    continue                  # lane c holds another case now (or none is left)
                _control_lane(lane, c, e, ed, T, v_max, u_hold, state, scratch, sw_step, sw_kind,
                              sw_gains, acc, record, out_e, out_edot, out_u, out_sat, out_theta,
                              out_kind, out_epoch)
                t_lane[c] = k * T
                c += 1
            if live == 0:
                break
            step_lanes(p, X, U, t_lane, T, substeps, amp, freq, dlimb, XN, UA, status, work,
                       live)
            live, upcoming = _settle_lanes(lane, live, upcoming, status, XN, groups, x0, kinds,
                                           gains, dist_amp, dist_freq, dist_limb, fail_step,
                                           fail_limb, fail_code, n)


@njit(cache=True, error_model='numpy')
def _control_lane(lane, c, e, ed, T, v_max, u_hold, state, scratch, sw_step, sw_kind, sw_gains,
                  acc, record, out_e, out_edot, out_u, out_sat, out_theta, out_kind, out_epoch):
    """Lane c's controllers at its step k, given its errors e, ed (rad, rad/s): for each limb the
    switches due at k, then the voltage [V] into U, the figures accumulated and (`record`) the
    step written to the out_* series of its case."""
    X, U, case, k_lane = lane[0], lane[1], lane[5], lane[6]
    kind, g, epoch, nxt = lane[7], lane[8], lane[9], lane[10]
    W = sw_step.shape[2]
    b = case[c]
    k = k_lane[c]
    t = k * T
    for i in range(3):
        while nxt[c, i] < W and sw_step[b, i, nxt[c, i]] == k:
            j = nxt[c, i]
            kind[c, i] = apply_switch(kind[c, i], g[c, i], state[b, i], scratch,
                                      sw_kind[b, i, j], sw_gains[b, i, j], True,
                                      e[i], ed[i], T, v_max, U[i, c])
            g[c, i, :] = sw_gains[b, i, j, :]
            epoch[c, i] += 1
            nxt[c, i] += 1
        ui, sat = limb_step(kind[c, i], g[c, i], state[b, i], e[i], ed[i], T, v_max)
        accumulate_figures(acc[b, i], t, e[i], ui, sat, u_hold[k, i], U[i, c])
        U[i, c] = ui
        if record:
            out_e[b, k, i] = e[i]
            out_edot[b, k, i] = ed[i]
            out_u[b, k, i] = ui
            out_sat[b, k, i] = sat
            out_theta[b, k, i] = X[i, c]
            out_kind[b, k, i] = kind[c, i]
            out_epoch[b, k, i] = epoch[c, i]


@njit(cache=True, error_model='numpy')
def _settle_lanes(lane, live, upcoming, status, XN, groups, x0, kinds, gains, dist_amp,
                  dist_freq, dist_limb, fail_step, fail_limb, fail_code, n):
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
            live, upcoming = _refill(lane, c, live, upcoming, groups, x0, kinds, gains,
                                     dist_amp, dist_freq, dist_limb, fail_step, n)
            # lane c holds a new case, or the last lane (already settled), or nothing
        else:
            c += 1
    return live, upcoming

@njit(cache=True, error_model='numpy')
def _new_lanes(lanes, gains_size, x0):
    """What the closed loop keeps per lane, as a tuple: the plant state X (9, L) and the command
    U (3, L) [V], the disturbance (amplitude [N m], frequency [Hz], limb), and the case index
    (-1: none), its step k, its controllers' kinds, gains, switch epochs and next switches."""
    X = np.empty((9, lanes))
    for c in range(lanes):
        X[:, c] = x0
    return (X, np.zeros((3, lanes)), np.zeros(lanes), np.zeros(lanes),
            np.zeros(lanes, dtype=np.int64), np.full(lanes, -1, dtype=np.int64),
            np.zeros(lanes, dtype=np.int64), np.zeros((lanes, 3), dtype=np.int64),
            np.zeros((lanes, 3, gains_size)), np.zeros((lanes, 3), dtype=np.int64),
            np.zeros((lanes, 3), dtype=np.int64))


@njit(cache=True, error_model='numpy')
def _start_case(lane, c, b, x0, kinds, gains, dist_amp, dist_freq, dist_limb, fail_step, n):
    """Lane c takes case b at its first step: at rest at x0, no command yet, its controllers."""
    X, U, amp, freq, dlimb, case, k, kind, g, epoch, nxt = lane
    case[c] = b
    k[c] = 0
    X[:, c] = x0
    U[:, c] = 0.0
    kind[c] = kinds[b]
    g[c] = gains[b]
    epoch[c] = 0
    nxt[c] = 0
    amp[c], freq[c], dlimb[c] = dist_amp[b], dist_freq[b], dist_limb[b]
    fail_step[b] = n


@njit(cache=True, error_model='numpy')
def _refill(lane, c, live, upcoming, groups, x0, kinds, gains, dist_amp, dist_freq, dist_limb,
            fail_step, n):
    """Lane c's case has ended: it takes the group's next case (`upcoming`), or, none being
    left, the last live lane moves into it. Returns (live, upcoming)."""
    if upcoming < kinds.shape[0]:
        _start_case(lane, c, upcoming, x0, kinds, gains, dist_amp, dist_freq, dist_limb,
                    fail_step, n)
        return live, upcoming + groups
    last = live - 1
    X, U, amp, freq, dlimb, case, k, kind, g, epoch, nxt = lane
    if c != last:
        X[:, c] = X[:, last]
        U[:, c] = U[:, last]
        amp[c], freq[c], dlimb[c] = amp[last], freq[last], dlimb[last]
        case[c], k[c] = case[last], k[last]
        kind[c] = kind[last]
        g[c] = g[last]
        epoch[c] = epoch[last]
        nxt[c] = nxt[last]
    case[last] = -1
    return last, upcoming


def lane_layout(cases: int, threads: int) -> tuple[int, int]:
    """(groups, lanes) of a batch of `cases` on `threads` threads: a group per thread (at most
    one per case), up to LANES lanes per group, no more lanes than a group has cases."""
    groups = max(1, min(threads, cases))
    return groups, max(1, min(LANES, -(-cases // groups)))


class Runner:
    """Plays closed-loop runs of one rig and one run description, one case or many at once."""

    def __init__(self, rig: Rig, run: Run, controllers: ControllersConfig | None = None):
        ref = joint_reference_run(rig, run)
        check_workspace(rig, run, ref=ref)
        self.rig, self.run = rig, run
        self.controllers = controllers if controllers is not None else ControllersConfig()
        self.p = rig.vector()
        n = run.steps
        self.t = ref["t"][:n]
        self.theta_ref = np.ascontiguousarray(ref["theta_ref"][:n])
        self.thetadot_ref = np.ascontiguousarray(ref["thetadot_ref"][:n])
        self.M_ref = ref["M_ref"][:n]
        self.u_hold = holding_voltages(self.p, self.M_ref)
        # MODEL.md section 10: at rest at the home pose, zero current
        self.x0 = np.zeros(9)
        self.x0[:3] = inverse_kinematics(self.p, np.asarray(rig.home, dtype=float))
        self.v_max = float(self.p[P_VMAX])

    def follow(self, path: JointPath) -> int:
        """Replace the reference from `path`'s first step on (`model.joint_path`), as the
        trajectory node does with a JointTrajectory it takes; returns that step. Raises
        JointPathRejected or WorkspaceError, the reference unchanged, for a path it cannot take."""
        return self._take_reference(followed_reference(
            self.p, path, self.run.period, self.t, self.theta_ref, self.thetadot_ref, self.M_ref))

    def move_to(self, target, start: float, duration: float) -> int:
        """Move the platform to `target` (3,) [m] from `start` over `duration` [s]
        (`model.joint_path.moved_to_target`), as the trajectory node does with a platform
        target; returns the first step changed. Raises as `follow` does."""
        return self._take_reference(moved_to_target(
            self.p, target, start, duration, self.run.period, self.t, self.theta_ref,
            self.thetadot_ref, self.M_ref))

    def move_along(self, points, times, start: float) -> int:
        """Move the platform centre through `points` (n, 3) [m] reached `times` (n,) [s] after
        `start` (`model.joint_path.moved_along`), as the trajectory node does with a platform
        path; returns the first step changed. Raises as `follow` does."""
        return self._take_reference(moved_along(
            self.p, points, times, start, self.run.period, self.t, self.theta_ref,
            self.thetadot_ref, self.M_ref))

    def _take_reference(self, rows) -> int:
        self.theta_ref, self.thetadot_ref, self.M_ref, first = rows
        self.u_hold = holding_voltages(self.p, self.M_ref)
        return first

    # ------------------------------------------------------------------------------------
    def _pack(self, cases: Sequence[Case]):
        B, W = len(cases), max([1] + [len(c.switches) for c in cases])
        names = [n for c in cases for n in c.controllers] + [s.controller for c in cases
                                                             for s in c.switches]
        vectors = {}

        def vector(gains, case):
            """Kernel gains vector of `gains` with the case's controller options."""
            opts = (case.gains if case.gains is not None else self.controllers).options
            if (gains, opts) not in vectors:
                vectors[gains, opts] = gains_vector(gains, opts, self.run.period,
                                                      self.run.steps)
            return vectors[gains, opts]

        for c in cases:
            for n in set(names):
                vector(self._gains_of(c, n), c)
            for s in c.switches:
                if s.gains is not None:
                    vector(s.gains, c)
        G = max(v.size for v in vectors.values())
        S = max(int(v[G_STATE_SIZE]) for v in vectors.values())
        kinds = np.zeros((B, 3), np.int64)
        gains = np.zeros((B, 3, G))
        state = np.zeros((B, 3, S))
        sw_step = np.full((B, 3, W), -1, np.int64)
        sw_kind = np.zeros((B, 3, W), np.int64)
        sw_gains = np.zeros((B, 3, W, G))
        for b, c in enumerate(cases):
            if len(c.controllers) != 3:
                raise ValueError(f"case {b}: expected one controller per limb (3), "
                                 f"got {c.controllers}")
            for i, name in enumerate(c.controllers):
                kinds[b, i] = kind_code(name)
                v = vector(self._gains_of(c, name), c)
                gains[b, i, :v.size] = v
                controller_activate(kinds[b, i], gains[b, i], state[b, i], False, 0.0)
            per_limb: dict[int, list[Switch]] = {1: [], 2: [], 3: []}
            for s in sorted(c.switches, key=lambda s: s.step):
                if s.limb not in per_limb:
                    raise ValueError(f"case {b}: switch limb must be 1, 2 or 3, got {s.limb}")
                if not 0 < s.step < self.run.steps:
                    raise ValueError(f"case {b}: switch step must be in 1..{self.run.steps - 1}, "
                                     f"got {s.step}")
                per_limb[s.limb].append(s)
            for limb, sws in per_limb.items():
                for j, s in enumerate(sws):
                    sw_step[b, limb - 1, j] = s.step
                    sw_kind[b, limb - 1, j] = kind_code(s.controller)
                    src = s.gains if s.gains is not None else self._gains_of(c, s.controller)
                    v = vector(src, c)
                    sw_gains[b, limb - 1, j, :v.size] = v
        d = self.run.disturbance
        dist_amp = np.array([d.amplitude if c.disturbance_amplitude is None
                             else c.disturbance_amplitude for c in cases], float)
        dist_freq = np.array([d.frequency if c.disturbance_frequency is None
                              else c.disturbance_frequency for c in cases], float)
        dist_limb = np.array([d.limb if c.disturbance_limb is None else c.disturbance_limb
                              for c in cases], np.int64)
        return kinds, gains, state, sw_step, sw_kind, sw_gains, dist_amp, dist_freq, dist_limb

    def _gains_of(self, case: Case, name: str):
        cfg = case.gains if case.gains is not None else self.controllers
        return cfg.gains(name)

    # ------------------------------------------------------------------------------------
    def simulate(self, cases: Sequence[Case], record: bool = True) -> list[CaseResult]:
        """Run every case; with `record`, keep the per-step series and per-segment reports."""
        cases = list(cases)
        packed = self._pack(cases)
        B, n = len(cases), self.run.steps
        shape = (B, n, 3) if record else (1, 1, 3)
        out_e, out_edot, out_u, out_theta = (np.zeros(shape) for _ in range(4))
        out_sat = np.zeros(shape, np.bool_)
        out_kind = np.zeros(shape, np.int64)
        out_epoch = np.zeros(shape, np.int64)
        acc = np.zeros((B, 3, ACC_SIZE))
        fail_step = np.zeros(B, np.int64)
        fail_limb = np.zeros(B, np.int64)
        fail_code = np.zeros(B, np.int64)
        run = self.run
        e_bound = math.radians(run.error_bound_deg)
        kinds, gains, state, sw_step, sw_kind, sw_gains, dist_amp, dist_freq, dist_limb = packed
        _closed_loop(self.p, run.period, run.substeps, self.theta_ref, self.thetadot_ref,
                     self.u_hold, self.x0,
                     e_bound, self.v_max, kinds, gains, state, sw_step, sw_kind, sw_gains,
                     dist_amp, dist_freq, dist_limb, record, out_e, out_edot, out_u, out_sat,
                     out_theta, out_kind, out_epoch, acc, fail_step, fail_limb, fail_code,
                     *lane_layout(B, numba.get_num_threads()))
        return [self._result(b, c, record, out_e, out_edot, out_u, out_sat, out_theta, out_kind,
                             out_epoch, acc, fail_step, fail_limb, fail_code)
                for b, c in enumerate(cases)]

    def _result(self, b, case, record, out_e, out_edot, out_u, out_sat, out_theta, out_kind,
                out_epoch, acc, fail_step, fail_limb, fail_code) -> CaseResult:
        T, n_run = self.run.period, int(fail_step[b])
        code = int(fail_code[b])
        stable = code == FAIL_NONE
        failure = failure_time = failure_limb = None
        if not stable:
            failure_time = n_run * T
            failure_limb = int(fail_limb[b]) or None
            failure = failure_message(code, failure_limb or 0, failure_time,
                                      self.run.error_bound_deg)
        result = CaseResult(case, stable, failure, failure_time, failure_limb, totals={})
        if record:
            n = n_run
            for i in range(3):
                s = LimbSeries(
                    step=np.arange(n), t=self.t[:n].copy(), error=out_e[b, :n, i].copy(),
                    error_rate=out_edot[b, :n, i].copy(), reference=self.theta_ref[:n, i].copy(),
                    position=out_theta[b, :n, i].copy(), voltage=out_u[b, :n, i].copy(),
                    saturated=out_sat[b, :n, i].copy(),
                    controller=np.array(KIND_NAMES)[out_kind[b, :n, i]],
                    epoch=out_epoch[b, :n, i].copy(), hold=self.u_hold[:n, i].copy())
                result.series[i + 1] = s
                result.reports[i + 1] = limb_report(s, T, self.v_max)
                result.totals[i + 1] = result.reports[i + 1]["total"]
            result.platform = platform_positions(self.p, out_theta[b, :n])
            result.platform_reference = self.M_ref[:n].copy()
        else:
            for i in range(3):
                result.totals[i + 1] = figures_from_accumulator(acc[b, i], T)
        return result

    def run_one(self, controllers: Sequence[str] = ("llfc", "llfc", "llfc"), *,
                switches: Sequence[Switch] = (), gains: ControllersConfig | None = None,
                disturbance_amplitude: float | None = None) -> CaseResult:
        """One recorded run: the convenience form of `simulate` for a single case."""
        case = Case(tuple(controllers), gains, tuple(switches), disturbance_amplitude)
        return self.simulate([case], record=True)[0]


def holding_voltages(p: np.ndarray, M: np.ndarray) -> np.ndarray:
    """Static holding voltages u_hold (n, 3) [V] of the limbs at the platform poses M (n, 3) [m]:
    u_hold,i = R tau_i / (N K_t), tau = `dynamics.static_torques` (at rest the motor current is
    u / R and the joint torque N K_t times it). Poses repeated in a row are computed once.

    One compiled kernel over the poses (`dynamics.static_torques_rows`, which `static_torques`
    calls for one pose), its 3x3 solve written out: the same numbers on every CPU.
    """
    M = np.asarray(M, float)
    out = np.empty((M.shape[0], 3))
    if M.shape[0] == 0:
        return out
    new = np.ones(M.shape[0], bool)             # a pose unlike the one before it
    new[1:] = np.any(M[1:] != M[:-1], axis=1)
    first = np.flatnonzero(new)
    scale = p[P_R] / (p[P_N] * p[P_KT])
    tau = static_torques_rows(p, M[first])
    out[:] = (scale * tau)[np.cumsum(new) - 1]
    return np.ascontiguousarray(out)
