"""The whole-body controller: prioritised tasks, constraints as objects, contacts optional.

Levels and weights
------------------
``levels`` is a list of priority levels, highest first; a level is a task or a list of tasks whose
weighted errors are summed. Level i is solved in the set of optima of the levels above
(lexicographic, strict priorities)::

    Γᵢ* ∈ argmin ‖Rᵢ Γ − bᵢ‖²   s.t.  lower ≤ C Γ ≤ upper,   R_j Γ = R_j Γ_j*  (j < i)

(rows R, b of :mod:`wbc.control.wholebody.problem`). The equalities hold the residual of every
level above at its optimum — unique, the objective being strictly convex in R Γ — so they describe
exactly the optimal set of those levels. They are enforced by parametrising Γ = Γ_{i−1}* + Z u with
Z an orthonormal basis of the null space of the stacked R_j Z (SVD, relative threshold
``rank_tol``): a lower level acts only through torques that change no higher level's task
acceleration, i.e. in the dynamically consistent null space of the levels above (Sentis and Khatib's
prioritisation; for force tasks in the metric Λ⁻¹, as the ``qp`` controller's primary).

After the user's levels comes the posture level (the acceleration energy of the deviation from Γ₀'s
motion, Gauss's principle — the ``ideal`` mapping's null-space choice; with ``rate_weight`` also
the torque change) and, with contacts, a last level: the least Γᵀ Φ Γ among what is left, the
internal-force torques, which move nothing and so are free in the posture level. As a level of its
own (not a small weight in the posture level) it makes the torques unique and well determined:
a weight of 1e-4 left H with eigenvalues 1e-8 of its largest along those directions, and
backends within their tolerances then disagreed by 100 N·m on the standing humanoid.

Without binding constraints each level is a linear least-squares problem (minimum-norm solution);
the controller tries that first and returns it when it satisfies every constraint
(``solver_status="unconstrained"``). With one force task, no contacts, no compensation and no rate
cost it returns instead ``wbc.control.mappings.ideal_from_terms`` — today's ``ideal_torques``, bit
for bit — when that is feasible (``solver_status="ideal"``). Otherwise each level is a dense QP
solved by ProxSuite (``solver="proxsuite"``, default) or any qpsolvers backend (``"osqp"``,
``"daqp"``, ``"quadprog"``, ``"clarabel"``, ``"proxqp"`` …).

A level whose QP fails (infeasible constraints, a backend error) stops the cascade; if it is the
first, the controller retries with the torque box alone and sets ``fallback`` (joint limits,
friction cones and rate limits dropped for that step, said in ``message``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from wbc.control.optimality import qp_kkt
from wbc.control.solution import INFEASIBLE, SOLVED
from wbc.control.wholebody.constraints import (
    Constraint,
    ConstraintRows,
    TorqueLimits,
    default_constraints,
)
from wbc.control.wholebody.level_qp import LevelRows, level_rows, primal_active_set, refine_working_set
from wbc.control.wholebody.problem import (
    Level,
    WholeBodyState,
    posture_residual,
    task_residual,
    torque_norm_residual,
)
from wbc.control.wholebody.tasks import ForceTask, WholeBodyTask
from wbc.exceptions import InvalidInputError, RankDeficientError
from wbc.model.contacts import as_contacts
from wbc.model.robot import Robot
from wbc.util.threads import blas_single_threaded
from wbc.util.validation import as_positive, as_vector

_BIG = 1e20

ACTIVE_SET = "active_set"
"""``solver_status`` of a step whose constrained levels all settled from the previous step's binding
rows (no backend call)."""

WARM_ROUNDS = 8
"""Active-set rounds (KKT solves) a level may take from the previous step's binding rows before its
backend is called."""

BACKEND_ROUNDS = 60
"""Rounds of the primal active-set method a level may take from its backend's answer (made feasible)
to the exact optimum."""

_ROUNDING = 1e-12
"""Singular values of a level's matrix in the null space of the levels above below this fraction of
the level matrix's Frobenius norm are rounding (the null space is built from products of
factorised matrices, exact only to ~1e-15 of their norms)."""


def _norm2(a: np.ndarray) -> float:
    """Largest singular value (spectral norm) of ``a``; 0 for an empty matrix."""
    return float(np.linalg.norm(a, 2)) if a.size else 0.0


PROXSUITE_SETTINGS = {
    "eps_abs": 1e-9,
    "eps_rel": 0.0,
    "eps_primal_inf": 1e-12,
    "eps_dual_inf": 1e-12,
    "max_iter": 200,
    "max_iter_in": 200,
}
"""ProxSuite settings of the level QPs (the keyword arguments of the controller override them): an
absolute tolerance of 1e-9 on problems normalised to trace(H)/n = 1; infeasibility thresholds far
below ProxSuite's defaults (1e-4), which declare degenerate but feasible levels — a face of the
torque box, bounds of very different scales — infeasible; and iteration limits that bound a step's
time (a level stopped there keeps a feasible iterate, or the optimum of the levels above)."""


@dataclass
class TaskResult:
    """What one task got: ``value`` is the produced force (force tasks, N or N·m, as the task
    measures it) or the task acceleration J q̈ + J̇ v (motion tasks); ``error = value − target``."""

    name: str
    kind: str
    level: int
    target: np.ndarray
    value: np.ndarray

    @property
    def error(self) -> np.ndarray:
        return self.value - self.target


@dataclass
class WholeBodySolution:
    """One control step of :class:`WholeBodyController`.

    Attributes:
        tau: actuated torques Γ_a (k; N or N·m), the total command (compensation included).
        acceleration: q̈ the torques cause under the contacts (nv), from the model.
        contact_forces: λ (n_c; environment on robot, contact frames).
        tasks: per task name, its :class:`TaskResult`.
        level_costs: ‖Rᵢ Γ − bᵢ‖² per level (user levels, then posture, then torque norm).
        status: ``"solved"``, ``"infeasible"``, ``"solver_error"`` or ``"invalid_input"``.
        solver_status: ``"ideal"``, ``"unconstrained"``, or the backend's status of the last QP.
        active: labels of the constraint rows at a bound (e.g. ``"torque:joint3"``).
        iterations: backend iterations summed over the levels.
        solve_time: wall time of the solve, s.
        fallback: True when the torques come from the retry with the torque box alone.
        message: what went wrong, if anything.
    """

    tau: np.ndarray
    acceleration: np.ndarray
    contact_forces: np.ndarray
    tasks: dict[str, TaskResult]
    level_costs: list[float]
    status: str
    solver_status: str
    active: list[str] = field(default_factory=list)
    iterations: int = 0
    solve_time: float = 0.0
    fallback: bool = False
    message: str = ""


@dataclass
class WholeBodyProblem:
    """The problem of one step (:meth:`WholeBodyController.problem`): ``levels`` as (R, b, task
    names), highest first — level i minimises ‖R Γ − b‖² among the minimisers of the levels above —
    and the constraints ``lower ≤ constraint_matrix Γ ≤ upper`` (one label per row)."""

    levels: list[tuple[np.ndarray, np.ndarray, list[str]]]
    constraint_matrix: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    labels: list[str]


def _as_levels(levels) -> list[list[WholeBodyTask]]:
    if isinstance(levels, WholeBodyTask):
        levels = [levels]
    if not isinstance(levels, (list, tuple)) or not levels:
        raise InvalidInputError("levels must be a non-empty list of levels (a task or a list of tasks each)")
    out = []
    for lv in levels:
        lv = [lv] if isinstance(lv, WholeBodyTask) else list(lv) if isinstance(lv, (list, tuple)) else None
        if not lv or not all(isinstance(t, WholeBodyTask) for t in lv):
            raise InvalidInputError(
                "each level must be a whole-body task or a non-empty list of them "
                "(ForceTask, FrameTask, ComTask, PostureTask, BaseOrientationTask)"
            )
        out.append(lv)
    names = [t.name for lv in out for t in lv]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise InvalidInputError(f"task names must be distinct, repeated: {dup} (give name=...)")
    return out


class WholeBodyController:
    """Prioritised whole-body torques under constraints (see the module docstring).

    Args:
        robot: the robot.
        levels: priority levels, highest first; each a task or a list of tasks (weights inside).
        constraints: constraint objects; default the torque box plus each contact's friction cone
            and centre of pressure (:func:`~wbc.control.wholebody.constraints.default_constraints`).
        contacts: rigid contacts (:class:`wbc.Contact`), default none.
        compensate: force tasks act on top of gravity and velocity terms (Λ ẍ = F with the
            actual ẍ), and the posture level holds against them; default False (the paper's
            mapping: the force of the torques alone).
        solver: ``"proxsuite"`` (default) or a qpsolvers backend name.
        rate_weight: weight of the torque-change cost ‖Γ − Γ_prev‖²_Φ in the posture level
            (dimensionless, relative to the acceleration energy); 0 disables it.
        rank_tol: relative singular-value threshold of the null-space bases.
        shortcut: try the least-squares (and, where it applies, ``ideal``) answer first.
        **settings: passed to the backend (ProxSuite: ``eps_abs``, ``max_iter`` …).
    """

    def __init__(
        self,
        robot: Robot,
        levels,
        *,
        constraints: list[Constraint] | None = None,
        contacts=None,
        compensate: bool = False,
        solver: str = "proxsuite",
        rate_weight: float = 0.0,
        rank_tol: float = 1e-9,
        shortcut: bool = True,
        **settings,
    ):
        if not isinstance(robot, Robot):
            raise InvalidInputError(f"robot must be a wbc.Robot, got {type(robot).__name__}")
        self.robot = robot
        self.levels = _as_levels(levels)
        self.contacts = as_contacts(contacts)
        self.constraints = default_constraints(self.contacts) if constraints is None else list(constraints)
        bad = [type(c).__name__ for c in self.constraints if not isinstance(c, Constraint)]
        if bad:
            raise InvalidInputError(f"constraints must be wbc whole-body Constraint objects, got {bad}")
        for lv in self.levels:
            for t in lv:
                if isinstance(t, ForceTask):
                    robot.frame_id(t.task.frame)  # UnknownFrameError now, not at the first step
        self.compensate = bool(compensate)
        self.solver = str(solver)
        if self.solver != "proxsuite":
            import qpsolvers

            if self.solver not in qpsolvers.available_solvers:
                raise InvalidInputError(
                    f"QP solver {self.solver!r} is not available; available: "
                    f"{['proxsuite', *qpsolvers.available_solvers]} (pip install qpsolvers[{self.solver}])"
                )
        self.rate_weight = as_positive(rate_weight, "rate_weight", allow_zero=True)
        self.rank_tol = as_positive(rank_tol, "rank_tol")
        self.shortcut = bool(shortcut)
        self.settings = dict(settings)
        self._tau_prev: np.ndarray | None = None
        self._work: dict[int, set[tuple[int, int]]] = {}  # per level: the last step's working rows
        self._bound: set[int] = set()  # levels where a row bound (positive multiplier) at the last step

    @property
    def tasks(self) -> list[WholeBodyTask]:
        """Every task, level by level."""
        return [t for lv in self.levels for t in lv]

    def reset(self) -> None:
        """Forget the previous torque (rate limit and rate cost start afresh) and the previous
        step's binding rows (the active-set warm start)."""
        self._tau_prev = None
        self._work = {}
        self._bound = set()

    # ------------------------------------------------------------------ the step
    @blas_single_threaded
    def solve(self, q, v, tau0=None) -> WholeBodySolution:
        """Torques for the state (q, v) and the tasks' current targets.

        Args:
            q: configuration (nq); v: velocity (nv; m/s, rad/s).
            tau0: posture torque Γ₀ (k; N or N·m), default zero.

        Raises:
            InvalidInputError: bad q, v or Γ₀ (shape, NaN/inf).
            RankDeficientError: a force task whose Λ does not exist at this state.
        """
        start = time.perf_counter()
        state, levels, cons, rows, tau0 = self._stated(q, v, tau0)
        sol = self._solve_levels(state, levels, cons, tau0, rows)
        if sol.status == SOLVED or sol.fallback:
            self._tau_prev = sol.tau.copy()
        sol.solve_time = time.perf_counter() - start
        return sol

    def problem(self, q, v, tau0=None) -> WholeBodyProblem:
        """The lexicographic problem the next :meth:`solve` at (q, v) answers, for inspection and
        independent checks: the levels (‖R Γ − b‖², highest first, then the posture level and, with
        contacts, the internal-force level) and the constraint rows lower ≤ C Γ ≤ upper. Like the
        first :meth:`solve`, a first call fixes the targets of the tasks that hold where they are
        first seen (a CoM or frame task without a target)."""
        _, levels, cons, _, _ = self._stated(q, v, tau0)
        C, lo, hi, labels = _stack(cons, self.robot.num_actuated)
        return WholeBodyProblem([(lv.matrix, lv.vector, list(lv.names)) for lv in levels], C, lo, hi, labels)

    def _stated(self, q, v, tau0):
        """(state, levels, constraint rows, task rows, Γ₀) of the step at (q, v)."""
        robot = self.robot
        k = robot.num_actuated
        tau0 = np.zeros(k) if tau0 is None else as_vector(tau0, k, "tau0")
        state = WholeBodyState(robot, q, v, self.contacts)
        rows = [[t.rows(state) for t in lv] for lv in self.levels]
        levels = []
        for lv, rlv in zip(self.levels, rows, strict=True):
            parts = [task_residual(state, r, self.compensate) for r in rlv]
            levels.append(
                Level(
                    np.vstack([p[0] for p in parts]),
                    np.concatenate([p[1] for p in parts]),
                    [t.name for t in lv],
                )
            )
        r, b = posture_residual(state, tau0, self.compensate, self._tau_prev, self.rate_weight)
        levels.append(Level(r, b, ["acceleration_energy"]))
        if self.contacts:  # internal forces move nothing: the least Γᵀ Φ Γ among them, a level below
            rn, bn = torque_norm_residual(state)
            levels.append(Level(rn, bn, ["internal_forces"]))
        cons = [c.rows(state, self._tau_prev) for c in self.constraints]
        return state, levels, cons, rows, tau0

    def _solve_levels(self, state, levels, cons, tau0, rows) -> WholeBodySolution:
        k = self.robot.num_actuated
        C, lo, hi, labels = _stack(cons, k)
        if self.shortcut and not self._bound:  # (rows bound at the last step: skip)
            tau = self._ideal_candidate(state, tau0)
            if tau is not None and _feasible(C, lo, hi, tau):
                return self._result(state, levels, rows, tau, C, lo, hi, labels, SOLVED, "ideal", 0)
            tau, _ = self._lexicographic(levels, k, None)
            if _feasible(C, lo, hi, tau):
                return self._result(state, levels, rows, tau, C, lo, hi, labels, SOLVED, "unconstrained", 0)
        try:
            self._bound = set()  # (filled by the levels this step reaches)
            tau, (status, iters) = self._lexicographic(levels, k, (C, lo, hi), warm=True)
            if not _feasible(C, lo, hi, tau, 1e-7):  # never a "solved" answer outside the constraints
                raise _LevelFailed(0, np.zeros(k), status, iters, "the answer violates the constraints")
            return self._result(state, levels, rows, tau, C, lo, hi, labels, SOLVED, status, iters)
        except _LevelFailed as exc:
            if exc.level > 0:  # the levels above were solved: keep their optimum
                return self._result(
                    state,
                    levels,
                    rows,
                    exc.x,
                    C,
                    lo,
                    hi,
                    labels,
                    SOLVED,
                    exc.status,
                    exc.iterations,
                    message=f"level {exc.level} ({', '.join(levels[exc.level].names)}): {exc.message}",
                )
            first = exc
        # the constraints cannot all hold: the torque box stays hard, the other rows become
        # soft — a first level minimises their violation ‖s‖² (slacks s: lower ≤ C Γ + s ≤ upper),
        # then the levels as before with s held at that optimum
        hard = [isinstance(c, TorqueLimits) for c in self.constraints]
        box = [r for r, h in zip(cons, hard, strict=True) if h]
        soft = [r for r, h in zip(cons, hard, strict=True) if not h]
        Cb, lob, hib, _ = _stack(box, k)
        Cs, los, his, _ = _stack(soft, k)
        ns = Cs.shape[0]
        aug_levels = [Level(np.hstack([np.zeros((ns, k)), np.eye(ns)]), np.zeros(ns), ["slack"])]
        for lv in levels:
            aug_levels.append(
                Level(np.hstack([lv.matrix, np.zeros((lv.matrix.shape[0], ns))]), lv.vector, lv.names)
            )
        aug_c = np.zeros((Cb.shape[0] + ns, k + ns))
        aug_c[: Cb.shape[0], :k] = Cb
        aug_c[Cb.shape[0] :, :k] = Cs
        aug_c[Cb.shape[0] :, k:] = np.eye(ns)
        aug = (aug_c, np.concatenate([lob, los]), np.concatenate([hib, his]))
        message = f"the constraints cannot hold together ({first.message}); their violation is minimised"
        try:
            x, (status, iters) = self._lexicographic(aug_levels, k + ns, aug)
            tau = x[:k]
            if _feasible(C, lo, hi, tau, 1e-9):
                # the least violation is zero: the constraints hold, and with the slacks held at
                # zero the levels are those of the problem itself (a level solver had failed)
                return self._result(
                    state,
                    levels,
                    rows,
                    tau,
                    C,
                    lo,
                    hi,
                    labels,
                    SOLVED,
                    status,
                    iters,
                    message=f"solved with the constraints as soft rows, violation 0 (first: {first.message})",
                )
        except _LevelFailed as exc:
            tau = np.clip(exc.x[:k], lob, hib) if lob.size else exc.x[:k]
            status, iters = exc.status, exc.iterations
            message += f"; {exc.message}"
        out = self._result(
            state, levels, rows, tau, C, lo, hi, labels, INFEASIBLE, status, iters, message=message
        )
        out.fallback = True
        return out

    def _ideal_candidate(self, state, tau0) -> np.ndarray | None:
        """Today's ``ideal_torques`` where it is this problem's unconstrained answer."""
        if (
            len(self.levels) != 1
            or len(self.levels[0]) != 1
            or not isinstance(self.levels[0][0], ForceTask)
            or self.contacts
            or self.compensate
            or (self.rate_weight > 0 and self._tau_prev is not None)
        ):
            return None
        from wbc.control.mappings import ideal_from_terms
        from wbc.dynamics.terms import compute_terms

        task = self.levels[0][0]
        try:
            return ideal_from_terms(compute_terms(self.robot, state.q, task.task), task.force, tau0)
        except RankDeficientError:
            return None

    def _lexicographic(
        self, levels: list[Level], k: int, cons, warm: bool = False
    ) -> tuple[np.ndarray, tuple[str, int]]:
        """Solve the levels in order in the null spaces of those above (module docstring);
        ``warm``: start each level's active-set method from its working set of the previous step."""
        x = np.zeros(k)
        Z = np.eye(k)
        status, iters = "unconstrained", 0
        # (a level all of whose entries are rounding of the others' scale — a CoM task on a free
        # robot, whose torques cannot move its centre of mass — is skipped like rounding in Z)
        top_norm = max((float(np.sqrt(np.sum(lv.matrix * lv.matrix))) for lv in levels), default=0.0)
        for i, lv in enumerate(levels):
            if Z.shape[1] == 0:
                break
            RZ = lv.matrix @ Z
            # rank decisions relative to the level's own matrix (and the largest level's): a level
            # that the null space of those above leaves with rounding only (the acceleration
            # energy on the internal-force torques) can change nothing there, and a threshold
            # relative to that rounding would call it full rank and take the null space from the
            # levels below
            noise = _ROUNDING * max(float(np.sqrt(np.sum(lv.matrix * lv.matrix))), top_norm)
            if not np.abs(RZ).max(initial=0.0) > noise:
                continue
            rhs = lv.vector - lv.matrix @ x
            strong = None
            if cons is None:
                u = np.linalg.lstsq(RZ, rhs, rcond=max(self.rank_tol, noise / max(_norm2(RZ), 1e-300)))[0]
            else:
                u, status, it, message, strong = self._qp(
                    RZ, rhs, Z, x, *cons, first=i == 0, level=i if warm else None
                )
                iters += it
                if u is None:
                    raise _LevelFailed(i, x, status, iters, message)
            x = x + Z @ u
            # the next levels keep this level's residual R Z u (its optimum is unique in R Γ) and
            # the constraints with a positive multiplier: every optimum of this level has them
            # active (a dual solution of a convex QP is complementary to every primal optimum)
            fixed = RZ if strong is None or not strong.any() else np.vstack([RZ, cons[0][strong] @ Z])
            s_u, s, vt = np.linalg.svd(fixed, full_matrices=True)
            top = float(s.max()) if s.size else 0.0
            rank = int((s > max(self.rank_tol * top, noise)).sum()) if top > 0 else 0
            Z = Z @ vt[rank:].T
        return x, (status, iters)

    def _qp(self, RZ, rhs, Z, x, C, lo, hi, first: bool = False, level: int | None = None):
        """min ‖RZ u − rhs‖² s.t. lo ≤ C (x + Z u) ≤ hi: (u or None, status, iterations, message,
        the rows of C with a positive multiplier). ``level``: the index under which the binding rows
        are kept from one step to the next (the active-set warm start; None: not kept)."""
        n = Z.shape[1]
        H = RZ.T @ RZ
        g = -RZ.T @ rhs
        scale = max(float(np.trace(H)) / n, 1e-300)
        H, g = H / scale, g / scale
        M, r = RZ / np.sqrt(scale), rhs / np.sqrt(scale)  # H = Mᵀ M, g = −Mᵀ r: the least-squares form
        CZ = C @ Z
        cx = C @ x
        keep = np.linalg.norm(CZ, axis=1) > 1e-12 * np.maximum(np.linalg.norm(C, axis=1), 1e-300)
        l = np.maximum(lo[keep] - cx[keep], -_BIG)
        u = np.minimum(hi[keep] - cx[keep], _BIG)
        if not first:
            # u = 0 (the optimum of the levels above) is feasible: relax each bound by the
            # rounding by which x may sit outside it, so that a backend never sees an empty set
            l, u = np.minimum(l, 0.0), np.maximum(u, 0.0)
        CZ = CZ[keep]
        rows = level_rows(CZ, l, u, np.flatnonzero(keep), _BIG)
        warm = self._work.get(level) if level is not None and self.shortcut else None
        if warm is not None:  # the previous step's binding rows, refined: exact when it settles
            got = refine_working_set(M, r, rows, rows.indices(warm), WARM_ROUNDS)
            if got is not None:
                return self._settled(got, rows, C.shape[0], level, ACTIVE_SET, 0)
        if self.solver == "proxsuite":
            out = _proxsuite(H, g, CZ, l, u, self.settings)
            if out[0] is None and _has_daqp():
                # a degenerate level (below the first, u = 0 is feasible by construction) or one
                # ProxSuite did not finish: DAQP's dual active set
                retry = _qpsolvers(H, g, CZ, l, u, "daqp", {})
                if retry[0] is not None:
                    out = (retry[0], f"{out[1]}→daqp", out[2], "", retry[4])
        else:
            out = _qpsolvers(H, g, CZ, l, u, self.solver, self.settings)
            if out[0] is None and first:  # (below the first level the primal method starts at u = 0)
                retry = _proxsuite(H, g, CZ, l, u, {})
                if retry[0] is None and self.solver != "daqp" and _has_daqp():
                    retry = _qpsolvers(H, g, CZ, l, u, "daqp", {})
                if retry[0] is not None:
                    out = (retry[0], f"{out[1]}→{retry[1]}", out[2] + retry[2], "", retry[4])
        if out[0] is not None:  # from the backend's answer, made feasible, to the exact optimum
            got = primal_active_set(M, r, rows, _feasible_toward_zero(rows, out[0], first), BACKEND_ROUNDS)
            if got is not None:
                return self._settled(got, rows, C.shape[0], level, out[1], out[2])
        if not first:  # u = 0 is feasible below the first level: the primal method from there
            got = primal_active_set(M, r, rows, np.zeros(n), BACKEND_ROUNDS)
            if got is not None:
                status = f"{out[1]}→active_set"
                return self._settled(got, rows, C.shape[0], level, status, out[2])
        if out[0] is not None and self.solver != "proxsuite" and not _level_optimal(H, g, CZ, l, u, out[0]):
            # an active-set backend on a level whose Hessian is singular (a task with fewer rows
            # than the null space it acts in) can stop short of the optimum: ProxSuite again
            retry = _proxsuite(H, g, CZ, l, u, {})
            out = (retry[0], f"{out[1]}→proxsuite", out[2] + retry[2], retry[3], retry[4])
        if level is not None:
            self._work.pop(level, None)
            self._bound.discard(level)
        if out[0] is not None and not _level_optimal(H, g, CZ, l, u, out[0], 1e-6):
            # no verified optimum of this level: the cascade stops here (the caller keeps the
            # optimum of the levels above, or for the first level the constraints' fallback)
            return None, out[1], out[2], f"{out[1]}: the level's answer fails its KKT check", None
        strong = np.zeros(C.shape[0], dtype=bool)
        if out[0] is not None and out[4] is not None:
            strong[np.flatnonzero(keep)] = out[4] > 1e-6
        x = out[0]
        if x is not None:  # the active set guessed at three tolerances: the best feasible optimum
            for tol in (1e-7, 1e-5, 1e-3):
                x = _polish(H, g, CZ, l, u, x, tol)
        return x, out[1], out[2], out[3], strong

    def _settled(self, got, rows: LevelRows, n_rows: int, level: int | None, status: str, iters: int):
        """_qp's answer from a settled active-set refinement (u, multipliers, working set, rounds)."""
        u, mult, work, rounds = got
        if level is not None:  # the next step's guess; the shortcut only where none of them binds
            self._work[level] = rows.keys(work)
            if (mult > 0).any():
                self._bound.add(level)
            else:
                self._bound.discard(level)
        strong = np.zeros(n_rows, dtype=bool)
        strong[rows.source[mult > 0]] = True  # (refine_working_set zeroes the insignificant ones)
        return u, status, iters + rounds, "", strong

    def _result(self, state, levels, rows, tau, C, lo, hi, labels, status, solver_status, iters, message=""):
        tau = np.asarray(tau, dtype=float)
        if C.shape[0]:  # rounding of the backend: project onto the box rows it is within 1e-9 of
            box = np.flatnonzero((np.abs(C).sum(axis=1) == 1) & (np.abs(C).max(axis=1) == 1))
            for r in box:
                j = int(np.flatnonzero(C[r])[0])
                tol = 1e-9 * max(1.0, abs(lo[r]), abs(hi[r]))
                if lo[r] - tol <= tau[j] < lo[r]:
                    tau[j] = lo[r]
                elif hi[r] < tau[j] <= hi[r] + tol:
                    tau[j] = hi[r]
        qdd = state.acceleration(tau)
        results = {}
        for i, (lv, rlv) in enumerate(zip(self.levels, rows, strict=True)):
            for t, r in zip(lv, rlv, strict=True):
                xdd = r.jacobian @ qdd + r.drift
                if r.kind == "force":
                    if not self.compensate:
                        xdd = r.jacobian @ (state.acc_map @ tau)
                    lam_inv = r.jacobian @ state.inverse_inertia @ r.jacobian.T
                    value = np.linalg.lstsq(lam_inv, xdd, rcond=1e-12)[0]
                else:
                    value = xdd
                results[t.name] = TaskResult(t.name, r.kind, i, r.target.copy(), value)
        costs = [float(np.sum((lv.matrix @ tau - lv.vector) ** 2)) for lv in levels]
        cx = C @ tau if C.shape[0] else np.zeros(0)
        tol = 1e-7 * np.maximum(
            1.0,
            np.maximum(np.abs(np.where(np.isfinite(lo), lo, 0)), np.abs(np.where(np.isfinite(hi), hi, 0))),
        )
        active = [labels[i] for i in np.flatnonzero((cx <= lo + tol) | (cx >= hi - tol))]
        return WholeBodySolution(
            tau,
            qdd,
            state.contact_forces(tau),
            results,
            costs,
            status,
            solver_status,
            sorted(set(active)),
            iters,
            0.0,
            False,
            message,
        )


class _LevelFailed(Exception):
    def __init__(self, level: int, x: np.ndarray, status: str, iterations: int, message: str):
        super().__init__(message)
        self.level, self.x, self.status, self.iterations, self.message = level, x, status, iterations, message


def _stack(cons: list[ConstraintRows], k: int):
    if not cons:
        return np.zeros((0, k)), np.zeros(0), np.zeros(0), []
    C = np.vstack([c.matrix for c in cons])
    lo = np.concatenate([c.lower for c in cons])
    hi = np.concatenate([c.upper for c in cons])
    labels = [lab for c in cons for lab in c.labels]
    return C, lo, hi, labels


def _feasible(C, lo, hi, tau, rtol: float = 1e-9) -> bool:
    if not C.shape[0]:
        return True
    cx = C @ tau
    tol = rtol * np.maximum(1.0, np.abs(cx))
    return bool(np.all(cx >= lo - tol) and np.all(cx <= hi + tol))


def _proxsuite(H, g, CZ, l, u, settings):
    import proxsuite

    n, m = H.shape[0], CZ.shape[0]
    qp = proxsuite.proxqp.dense.QP(n, 0, m)
    settings = {**PROXSUITE_SETTINGS, **settings}
    for key, value in settings.items():
        if not hasattr(qp.settings, key):
            raise InvalidInputError(f"unknown ProxSuite setting {key!r}")
        setattr(qp.settings, key, value)
    # warm start at u = 0, the optimum of the levels above, which is feasible (a cold start can
    # report a degenerate level, one whose feasible set is a face of the torque box, infeasible)
    qp.settings.initial_guess = proxsuite.proxqp.InitialGuess.WARM_START
    qp.init(H, g, None, None, CZ if m else None, l if m else None, u if m else None)
    qp.solve(np.zeros(n), None, np.zeros(m))
    info = qp.results.info
    status = str(info.status).split(".")[-1]
    x = qp.results.x
    if np.isfinite(x).all() and (
        status == "PROXQP_SOLVED"
        or (status == "PROXQP_MAX_ITER_REACHED" and _within(CZ, l, u, x, 10 * float(settings["eps_abs"])))
    ):  # (at the iteration limit a feasible iterate is kept: its level cost is within tolerance)
        return x.copy(), status, int(info.iter), "", np.abs(qp.results.z) if m else None
    return None, status, int(info.iter), f"ProxSuite: {status}", None


def _polish(H, g, CZ, l, u, x, tol: float = 1e-7):
    """The exact optimum on the backend's active set: min ½ xᵀ H x + gᵀ x with the rows within
    ``tol`` (relative) of a bound as equalities, by a least-squares solve of the KKT system; kept when
    it is feasible and not worse (the backend stops at its tolerance, 1e-9 on the normalised
    problem, which leaves up to ~1e-6 of a level's cost)."""
    n = x.shape[0]
    if CZ.shape[0]:
        cx = CZ @ x
        at_lo = cx - l <= tol * np.maximum(1.0, np.abs(l))
        at_hi = u - cx <= tol * np.maximum(1.0, np.abs(u))
        act = at_lo | at_hi
        a = CZ[act]
        b = np.where(at_hi, u, l)[act]
    else:
        a, b = np.zeros((0, n)), np.zeros(0)
    m = a.shape[0]
    kkt = np.zeros((n + m, n + m))
    kkt[:n, :n], kkt[:n, n:], kkt[n:, :n] = H, a.T, a
    sol = np.linalg.lstsq(kkt, np.concatenate([-g, b]), rcond=1e-13)[0]
    xp = sol[:n]
    if not np.isfinite(xp).all() or not _within(CZ, l, u, xp, 1e-10):
        return x

    def f(z):
        return 0.5 * z @ H @ z + g @ z

    return xp if f(xp) <= f(x) + 1e-15 * (1.0 + abs(f(x))) else x


def _feasible_toward_zero(rows: LevelRows, u: np.ndarray, first: bool) -> np.ndarray:
    """The backend's answer made exactly feasible: t u with the largest t ≤ 1 inside every row (u = 0,
    the optimum of the levels above, is feasible below the first level); the first level's answer
    as it is."""
    if first or not rows.b.size:
        return u
    au = rows.A @ u
    over = au > rows.b
    if not over.any():
        return u
    t = float(np.min(np.maximum(rows.b[over], 0.0) / au[over]))
    return max(0.0, min(1.0, t)) * u


def _level_optimal(H, g, CZ, l, u, x, tol: float = 1e-10) -> bool:
    """The KKT conditions of a level QP at x (:func:`wbc.control.optimality.qp_kkt`), to ``tol``."""
    fin_u, fin_l = u < _BIG, l > -_BIG
    G = np.vstack([CZ[fin_u], -CZ[fin_l]])
    h = np.concatenate([u[fin_u], -l[fin_l]])
    n = x.size
    return qp_kkt(H, g, G, h, np.full(n, -np.inf), np.full(n, np.inf), x, tol).optimal


def _within(CZ, l, u, x, tol: float) -> bool:
    if not CZ.shape[0]:
        return True
    cx = CZ @ x
    below = cx >= l - tol * np.maximum(1.0, np.abs(l))
    above = cx <= u + tol * np.maximum(1.0, np.abs(u))
    return bool(np.all(below) and np.all(above))


def _qpsolvers(H, g, CZ, l, u, solver, settings):
    import qpsolvers

    fin_u, fin_l = u < _BIG, l > -_BIG
    G = np.vstack([CZ[fin_u], -CZ[fin_l]]) if CZ.shape[0] else None
    h = np.concatenate([u[fin_u], -l[fin_l]]) if CZ.shape[0] else None
    opts = dict(settings)
    H = H + 1e-12 * np.eye(H.shape[0])  # (H is normalised to trace/n = 1: PD for quadprog)
    problem = qpsolvers.Problem(
        H, g, G if G is not None and G.shape[0] else None, h if h is not None and h.size else None
    )
    try:
        sol = qpsolvers.solve_problem(problem, solver=solver, **opts)
    except Exception as exc:  # a backend's own error: reported, not raised
        return None, "error", 0, f"{solver}: {exc}", None
    if sol.found and sol.x is not None and np.isfinite(sol.x).all():
        duals = None
        if sol.z is not None and G is not None and len(sol.z) == G.shape[0]:
            duals = np.zeros(CZ.shape[0])
            nu = int(fin_u.sum())
            duals[np.flatnonzero(fin_u)] += np.abs(sol.z[:nu])
            duals[np.flatnonzero(fin_l)] += np.abs(sol.z[nu:])
        return np.asarray(sol.x, dtype=float), "solved", 0, "", duals
    return None, "not_found", 0, f"{solver}: no solution found", None


def _has_daqp() -> bool:
    import qpsolvers

    return "daqp" in qpsolvers.available_solvers
