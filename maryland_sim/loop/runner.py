"""The closed-loop runner: the whole rig without DDS, step for step the lockstep sequence.

At step k (t_k = k T) the controller of limb i sees e_i(t_k) = theta_ref,i(t_k) - theta_i(t_k) and
de_i(t_k) from the state's velocity and the reference rate; its voltage is held over
[t_k, t_k+1] while the plant integrates (DESIGN.md, "Lockstep"). On a lab rig (`loop.lab`,
MODEL.md section 11) it sees the measured angle and the estimated velocity instead, and the
motor gets its command d steps later at the PWM's resolution; the figures are of the true error
and the applied voltage. Every part of the step (error,
error bound, switch, controller update, saturation flag, figures) is a kernel of `loop.step` that
the ROS 2 graph's nodes call too, with the same compiled plant, so the two give the same numbers.

Many independent cases (controllers, gains, disturbances, switch schedules) advance together in
one compiled loop (`simulate`); a single run is a batch of one. Cases run in parallel over the
machine's cores.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import Sequence

import numba
import numpy as np
from numba import njit, prange

from maryland_control.controllers import (
    G_FUZZY,
    G_STATE_SIZE,
    KIND_NAMES,
    controller_activate,
    gains_vector,
    kind_code,
)
from maryland_control.fuzzy import FZ_LEN
from maryland_control.gains import ControllersConfig
from maryland_sim.base.config import P_KT, P_N, P_R, P_VMAX, Rig, Run, check_sampling
from maryland_sim.loop.lab import LAB_DELAY, angle_noise, lab_vector
from maryland_sim.loop.lane_step import check_lanes, control_lanes, new_seen, sense_lane
from maryland_sim.loop.lanes import new_lab_lanes, new_lanes, settle_lanes, start_case
from maryland_sim.loop.metrics import Figures, LimbSeries, figures_from_accumulator, limb_report
from maryland_sim.loop.step import ACC_SIZE, FAIL_NONE, failure_message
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
from maryland_sim.model.plant import lane_scratch, step_lanes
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
    # per limb, the figures of the run's first `head_steps` steps (`simulate`), None when the
    # run stopped before
    head_totals: dict[int, Figures] | None = None


@njit(cache=True, error_model='numpy', parallel=True)
def _closed_loop(p, T, substeps, theta_ref, thetadot_ref, u_hold, x0, e_bound, v_max,
                 kinds, gains, table_of, tables, state, sw_step, sw_kind, sw_gains, sw_table,
                 dist_amp, dist_freq, dist_limb, lab, noise, record,
                 out_e, out_edot, out_u, out_sat, out_theta, out_kind, out_epoch,
                 acc, head_steps, acc_head, fail_step, fail_limb, fail_code, groups, lanes):
    """Advance every case of the batch through all steps of the run: the step of `loop.step`,
    with the lab rig's sensing and actuation (`loop.lab`: `lab` its settings, noise (3, n) the
    angle noise [rad] per limb and step, or (3, 0) for none), in the phases of `loop.lane_step`.
    `tables` holds one copy of each fuzzy block of the batch; table_of (B, 3) and sw_table
    (B, 3, W) name the row each case's and switch's gains read (-1: no fuzzy block). acc_head
    gets each case's figures sums as they stand after its first `head_steps` steps.

    The cases are dealt to `groups` groups (g, g + groups, ...), which run on numba's threads.
    A group steps up to `lanes` cases side by side through `plant.step_lanes`, each lane at its
    own step. When a lane's case ends (its run done, or stopped) the lane takes the group's
    next case at once; once none is left, the group's last lane moves into the hole, so that
    the cases in hand always fill the first lanes (what `step_lanes` computes). Each case's
    numbers are those it has on its own.
    """
    n = theta_ref.shape[0]
    batch = (kinds, gains, table_of, dist_amp, dist_freq, dist_limb)
    for grp in prange(groups):
        lane = new_lanes(lanes, gains.shape[2], x0)
        lab_lane = new_lab_lanes(lanes, int(lab[LAB_DELAY]))
        X, U, amp, freq, dlimb, case, k_lane = lane[:7]
        XN = np.empty((9, lanes))
        UA = np.empty((3, lanes))
        t_lane = np.zeros(lanes)
        status = np.zeros(lanes, dtype=np.int64)
        scratch = np.empty(state.shape[2])
        seen = new_seen(lanes)
        e, ed = np.empty(3), np.empty(3)
        work = lane_scratch(lanes)
        upcoming = np.int64(grp)      # (a prange index is unsigned: int64 + uint64 is a float)
        live = 0
        while live < lanes and upcoming < kinds.shape[0]:
            start_case(lane, lab_lane, live, upcoming, x0, batch, fail_step, n)
            upcoming += groups
            live += 1
        while live > 0:
            for c in range(live):
                sense_lane(lab_lane, c, k_lane[c], X, theta_ref, thetadot_ref, lab, noise, T,
                           seen)
            live, upcoming = check_lanes(lane, lab_lane, live, upcoming, groups, x0, batch,
                                         fail_step, fail_limb, fail_code, n, e_bound, theta_ref,
                                         thetadot_ref, lab, noise, T, seen, e, ed)
            if live == 0:
                break
            control_lanes(lane, lab_lane, live, seen, T, v_max, lab, u_hold, state, scratch,
                          sw_step, sw_kind, sw_gains, sw_table, tables, acc, head_steps,
                          acc_head, record, out_e, out_edot, out_u, out_sat, out_theta,
                          out_kind, out_epoch, t_lane)
            step_lanes(p, X, U, t_lane, T, substeps, amp, freq, dlimb, XN, UA, status, work,
                       live)
            live, upcoming = settle_lanes(lane, lab_lane, live, upcoming, status, XN, groups, x0,
                                          batch, fail_step, fail_limb, fail_code, n)


def _fuzzy_row(shared: dict, v: np.ndarray) -> int:
    """The row of the shared fuzzy tables holding gains vector v's fuzzy block, added to
    `shared` (block bytes -> row) when new; -1 when v has no fuzzy block."""
    f = int(v[G_FUZZY])
    if f == 0:
        return -1
    return shared.setdefault(v[f:f + int(v[f + FZ_LEN])].tobytes(), len(shared))


def _fuzzy_tables(shared: dict) -> np.ndarray:
    """The shared fuzzy tables (rows, length) of `shared` (`_fuzzy_row`), one row at least."""
    blocks = [np.frombuffer(k) for k in shared]
    tables = np.zeros((max(1, len(blocks)), max([1] + [t.size for t in blocks])))
    for row, t in enumerate(blocks):
        tables[row, :t.size] = t
    return tables


#: The most lanes a group steps side by side. A group takes all its cases at once up to this:
#: the step's fixed costs (the phases' calls and loops, the bookkeeping) are shared by more
#: lanes, and no tail of a few live lanes runs a batch's last cases nearly alone. A tuner's
#: batch of 50 on one thread, the other core idle, costs 10-19 % less per case-step in 50 lanes
#: than in 16, and 200 cases less again in 200; with both cores running a batch each (the
#: study's two workers) the difference was within this machine's noise (4 % or less).
CLOSED_LOOP_LANES = 256


def lane_layout(cases: int, threads: int) -> tuple[int, int]:
    """(groups, lanes) of a batch of `cases` on `threads` threads: a group per thread (at most
    one per case), up to CLOSED_LOOP_LANES lanes per group, no more lanes than a group has
    cases."""
    groups = max(1, min(threads, cases))
    return groups, max(1, min(CLOSED_LOOP_LANES, -(-cases // groups)))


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
        check_sampling(rig, run)
        self.lab = lab_vector(rig, run)
        self.noise = np.ascontiguousarray(np.stack([angle_noise(rig, run, limb, n)
                                                    for limb in (1, 2, 3)]))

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
        shared: dict[bytes, int] = {}          # each fuzzy block once: its row of `tables`
        table = functools.partial(_fuzzy_row, shared)
        G = max(v.size for v in vectors.values())
        S = max(int(v[G_STATE_SIZE]) for v in vectors.values())
        kinds = np.zeros((B, 3), np.int64)
        gains = np.zeros((B, 3, G))
        state = np.zeros((B, 3, S))
        sw_step = np.full((B, 3, W), -1, np.int64)
        sw_kind = np.zeros((B, 3, W), np.int64)
        sw_gains = np.zeros((B, 3, W, G))
        table_of = np.full((B, 3), -1, np.int64)
        sw_table = np.full((B, 3, W), -1, np.int64)
        for b, c in enumerate(cases):
            if len(c.controllers) != 3:
                raise ValueError(f"case {b}: expected one controller per limb (3), "
                                 f"got {c.controllers}")
            for i, name in enumerate(c.controllers):
                kinds[b, i] = kind_code(name)
                v = vector(self._gains_of(c, name), c)
                gains[b, i, :v.size] = v
                table_of[b, i] = table(v)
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
                    sw_table[b, limb - 1, j] = table(v)
        d = self.run.disturbance
        dist_amp = np.array([d.amplitude if c.disturbance_amplitude is None
                             else c.disturbance_amplitude for c in cases], float)
        dist_freq = np.array([d.frequency if c.disturbance_frequency is None
                              else c.disturbance_frequency for c in cases], float)
        dist_limb = np.array([d.limb if c.disturbance_limb is None else c.disturbance_limb
                              for c in cases], np.int64)
        return (kinds, gains, table_of, _fuzzy_tables(shared), state, sw_step, sw_kind,
                sw_gains, sw_table, dist_amp, dist_freq, dist_limb)

    def _gains_of(self, case: Case, name: str):
        cfg = case.gains if case.gains is not None else self.controllers
        return cfg.gains(name)

    # ------------------------------------------------------------------------------------
    def simulate(self, cases: Sequence[Case], record: bool = True,
                 head_steps: int = 0) -> list[CaseResult]:
        """Run every case; with `record`, keep the per-step series and per-segment reports;
        with `head_steps` (in 1..steps - 1), the `head_totals` of each result that ran past
        them too: the figures of its first head_steps steps, those of the run cut there."""
        if not 0 <= head_steps < self.run.steps:
            raise ValueError(f"head_steps must be in 0..{self.run.steps - 1}, got {head_steps}")
        cases = list(cases)
        packed = self._pack(cases)
        B, n = len(cases), self.run.steps
        shape = (B, n, 3) if record else (1, 1, 3)
        out_e, out_edot, out_u, out_theta = (np.zeros(shape) for _ in range(4))
        out_sat = np.zeros(shape, np.bool_)
        out_kind = np.zeros(shape, np.int64)
        out_epoch = np.zeros(shape, np.int64)
        acc = np.zeros((B, 3, ACC_SIZE))
        acc_head = np.zeros((B, 3, ACC_SIZE))
        fail_step = np.zeros(B, np.int64)
        fail_limb = np.zeros(B, np.int64)
        fail_code = np.zeros(B, np.int64)
        run = self.run
        e_bound = math.radians(run.error_bound_deg)
        _closed_loop(self.p, run.period, run.substeps, self.theta_ref, self.thetadot_ref,
                     self.u_hold, self.x0,
                     e_bound, self.v_max, *packed, self.lab, self.noise, record, out_e,
                     out_edot, out_u, out_sat,
                     out_theta, out_kind, out_epoch, acc, head_steps if head_steps else -1,
                     acc_head, fail_step, fail_limb, fail_code,
                     *lane_layout(B, numba.get_num_threads()))
        results = [self._result(b, c, record, out_e, out_edot, out_u, out_sat, out_theta,
                                out_kind, out_epoch, acc, fail_step, fail_limb, fail_code)
                   for b, c in enumerate(cases)]
        for b, r in enumerate(results):
            if head_steps and int(fail_step[b]) > head_steps:
                r.head_totals = {i + 1: figures_from_accumulator(acc_head[b, i], run.period)
                                 for i in range(3)}
        return results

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
