"""The QP with contact forces: actuated torques under torque limits, friction cones and CoP limits.

The problem
-----------
Decision variables of the whole-body problem: q̈ (nv), Γ (k) and the contact forces λ (n_c), with
the dynamics and contact equalities (C1)–(C2) of :mod:`wbc.dynamics.contact_terms`. When the stacked contact
Jacobian J_c has full row rank (checked: else ``RedundantContactsError``) those equalities have
exactly one solution (q̈, λ) for every Γ — λ(Γ) = λ₀ − K Γ (C3) and q̈(Γ) (C4) — so both are
eliminated exactly and the QP is solved in Γ alone (k variables; the answer is that of the dense
(q̈, Γ, λ) problem). With Γ* the contact ideal torques (C11, :mod:`wbc.control.contact_mappings`)::

    minimise    ‖X_c (Γ − Γ_h) − F_d‖²_{Λ_t⁻¹}                                   (task force)
                + w ‖q̈(Γ) − q̈(Γ*)‖²_A − w ‖X_c (Γ − Γ*)‖²_{Λ_t⁻¹}               (null-space motion)
                + ε ‖Γ − Γ*‖²_Φ                                                  (internal forces)   (Q1)
    subject to  τ_min ≤ Γ ≤ τ_max                                   (torque limits, a box)
                C (λ₀ − K Γ) ≥ b                                    (contact cones, C Λ ≥ b)

(with ``hold=False`` Γ_h is taken as 0). X_c = Λ_t J A_c⁻¹ Sᵀ is the force the torques produce at
the task frame with the contacts held (C6) and Λ_t⁻¹ = J A_c⁻¹ Jᵀ the metric of the free-floating
QP (:mod:`wbc.control.qp`) with A⁻¹ → A_c⁻¹: ‖·‖_{Λ_t⁻¹} is the task-acceleration error weighted by the
task inertia. (C, b) = :func:`wbc.model.contacts.stacked_cone` (unilateral normal force ≥
``min_normal_force``, the inscribed friction pyramid, for surface contacts the CoP rectangle and the
twisting-moment rows of the sole's contact wrench cone; a grasp has none), rows scaled to N by
:func:`wbc.model.contacts.cone_row_scale`.

Why these three terms
---------------------
All three are energies of the change Γ − Γ* the limits force on the ideal torques, in one unit.
q̈(Γ) − q̈(Γ*) = A_c⁻¹ Sᵀ (Γ − Γ*), so ‖q̈ − q̈*‖²_A = (Γ − Γ*)ᵀ Φ_c (Γ − Γ*) with Φ_c = S A_c⁻¹ Sᵀ
= Bᵀ B, the acceleration energy under the contacts (Gauss); its part along the task is the force
error ‖X_c (Γ − Γ*)‖²_{Λ_t⁻¹} = ‖P (Γ − Γ*)‖², P = U_Cᵀ B. The second line is the rest, the
acceleration of everything else (null-space motion), weighted by w = ``motion_weight`` (default
0.1: a unit of task-acceleration error costs ten of null-space acceleration). And because
J_c q̈ = 0, Φ = Φ_c + Kᵀ Λ_c⁻¹ K: the free-floating metric is that acceleration energy plus the
energy of the change of the contact forces λ. The torques Φ_c does not see (the null space of B,
internal-force torques: they move λ, not the robot) are therefore fixed by the ε-term alone
(ε = ``secondary_weight`` · trace(D_c Λ_t D_cᵀ), default 1e-8): they are the QP's first resort to
bring λ into the cones, nearly free, and among them the QP takes the least change of λ.

Consistency with the ideal's weight: Γ* minimises (Γ − Γ_h − Γ₀)ᵀ (Φ_c + δ Φ)(Γ − Γ_h − Γ₀),
δ → 0, under the force (C11–C13), so Φ_c (Γ* − Γ_h − Γ₀) ∈ range(X_cᵀ). On the set where the force
is exact (P (Γ − Γ*) = 0) the objective (Q1) is w (Γ − Γ*)ᵀ Φ_c (Γ − Γ*) + ε ‖Γ − Γ*‖²_Φ, and its
Φ_c part equals w (Γ − Γ_h − Γ₀)ᵀ Φ_c (Γ − Γ_h − Γ₀) up to a constant: the QP ranks the torques
that produce the force exactly as the ideal mapping does (the ε-term, centred on Γ*, is that
mapping's tie-break with δ = ε/w; Γ* has the internal-force part of Γ_h + Γ₀). With the previous
ideal weight Φ the motion term measured the distance from torques that were not of least Φ_c.

Why not the force alone (a lexicographic primary): when torque limits bind, the force-optimal set
is reached by accelerating the whole body — on the standing humanoid with μ = 0.05 asked for
250 N sideways the force-only optimum (w = 1e-4) is 225 N with max |q̈| ≈ 5.3e4 rad/s² (the
ideal torques for 225 N accelerate it at 3.2e3): in closed loop that throws the robot around.
With w = 0.1 the QP gives 198 N at max |q̈| 3.0e3 (the ideal for 198 N: 2.8e3), soles 122 /
643 N. w is the trade-off, stated: smaller w buys force with motion (w = 1e-3: 220 N at
3.4e4 rad/s²), larger w approaches Gauss's principle (w = 1: min ‖q̈ − q̈*‖_A, 197 N). When only
cones bind and the internal forces can fix them, the force and the motion are kept (to ~ε).
When they cannot — the ideal's motion itself needs more friction than the soles have — the motion
changes and force is traded at w: a 150 N sideways push on μ = 0.05 is produced 0.12 N short
(w = 0.1; 1.3e-4 N with w = 1e-4), because the constrained-weight Γ* makes the force with
whole-body motion whose momentum the soles must supply (its λ: one sole at −518 N). (With the
previous, free-floating ideal weight Γ* moved mostly the arm, the internal forces sufficed and
that push was exact to 7e-7 N; docs/contacts.md.)

Every term vanishes at Γ*, so for all w, ε > 0 Γ* is the unconstrained minimiser: when Γ* is
within the limits and the cones (to 1e-9 relative) it is returned as it is
(``solver_status="skipped"``): then the QP equals the contact ideal exactly.

Matrices: with C = U_C R_C (QR, :mod:`wbc.dynamics.contact_terms`) ‖X_c Γ' − F‖_{Λ_t⁻¹} = ‖P Γ' − R_C F‖;
in ½ Γᵀ H Γ + gᵀ Γ form H = Pᵀ P + W, W = w (Φ_c − Pᵀ P) + ε Φ (positive definite),
g = −Pᵀ (R_C F_d + P Γ_h) − W Γ*. ε is relative to the primary's scale in y = L_M⁻¹ Γ (whose
eigenvalues are in [0, 1]), as in :mod:`wbc.control.qp`; w needs no scale (same unit as the primary).
H has eigenvalues ~ε of its largest along the internal-force torques only (before: along the
whole null space of X_c, k − m directions), which makes the answer unique to ~1e-8 relative
whatever the solver (ProxSuite + polish, the active set, DAQP, quadprog; docs/contacts.md).

Solver
------
First (``shortcut=True``, with ``polish``) the active-set method of :func:`_polish` alone,
warm-started with the previous step's working set (or the rows the ideal torques violate): the
constraints that bind tend to stay the same from one control step to the next, so one or two KKT
solves usually settle it. Its answer is accepted only when the KKT conditions hold (then
``solver_status="active_set"``, ``iterations`` = its rounds); else ProxSuite is run:
one persistent ProxSuite dense QP (``proxsuite.proxqp.dense.QP(k, 0, n_cone, box_constraints=True)``),
``init`` once and ``update`` at every later step, warm-started (``InitialGuess.WARM_START``,
``solve(x0, None, None)``) with the contact ideal torques clipped into the box. The problem is
Jacobi-scaled (Γ = c · d ∘ z, d_i = H_ii^{-1/2}, c the magnitude of the warm start; cone rows then
normalised to unit norm) so that ProxSuite sees a unit-diagonal Hessian and O(1) variables; its
tolerance is ``eps_abs=1e-9`` on that scaled problem. The answer is then polished: the equality-
constrained QP on the active set read off ProxSuite's multipliers is solved exactly (one KKT
system), rows with a wrong-sign multiplier dropped and violated rows added until the KKT conditions
hold (primal and dual feasible, stationary; ``ContactSolution.polished``); else ProxSuite's answer
is kept.

Failures never give NaN torques
-------------------------------
Wrong shapes raise :class:`~wbc.exceptions.InvalidInputError` (a programming error). Non-finite
q, v, force or Γ₀ (a sensor glitch): ``status="invalid_input"``, ``fallback=True`` (zero torques
for a non-finite q; else the fallback torques computed with the bad entries taken as 0). An
infeasible problem (the cones and the torque limits cannot hold together: the robot would slip,
tip or fall), an unconverged or failing solver: ``fallback=True``, ``status`` one of
``"infeasible"``, ``"max_iter"``, ``"solver_error"``, and the fallback torques: Γ_h + α (Γ* − Γ_h)
with the largest α ∈ [0, 1] within the box when Γ_h itself is (the holding kept, the force part
reduced), else Γ* scaled uniformly into the box. They may violate the cones: ``cone_margin`` < 0
says by how much. Redundant contacts, or a task direction the contacts hold still, give
``status="solver_error"`` with the holding torques (or zero) clipped into the box.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from wbc.control import solution as _st
from wbc.control.contact_mappings import force_torques
from wbc.control.qp_backends import import_proxsuite, proxsuite_status
from wbc.control.qp_common import (
    ABSURD_RATIO,
    BACKEND_RATIO,
    QPControllerBase,
    as_vector,
    check_positive,
    check_robot_task,
    checked_proxsuite_settings,
    limit_thresholds,
    non_finite_message,
    scale_into,
)
from wbc.dynamics.contact_terms import (
    ContactTerms,
    RedundantContactsError,
    TaskBlockedError,
    compute_contact_terms,
    contact_frame_ids,
)
from wbc.dynamics.terms import DEFAULT_RCOND
from wbc.exceptions import InvalidInputError, RankDeficientError
from wbc.model.contacts import as_contacts, cone_row_scale, split_forces, stacked_cone
from wbc.model.robot import Robot, parse_torque_limits
from wbc.model.task import Task
from wbc.util import linalg

DEFAULT_SECONDARY_WEIGHT = 1e-8
"""ε of the internal-force term ε ‖Γ − Γ*‖²_Φ, relative to the primary's scale (as :mod:`wbc.control.qp`)."""

DEFAULT_MOTION_WEIGHT = 0.1
"""w: weight of the acceleration energy the torques cause outside the task (the null-space motion),
relative to the task-force error (both in the same unit: A-weighted acceleration energy); module doc."""

DEFAULT_DAMPING = 1e-3
"""Damping of the contact ideal torques used as warm start / fallback when X_c is rank deficient."""

SKIPPED = "skipped"
"""``ContactSolution.solver_status`` when the contact ideal torques satisfy every constraint."""

ACTIVE_SET = "active_set"
"""``ContactSolution.solver_status`` when the warm-started active-set method alone found the verified
optimum (ProxSuite not run)."""

FEASIBILITY_TOL = 1e-9
"""Relative tolerance of the constraint checks (box: of the largest finite limit; cones: of the
largest contact-force component, N)."""

HOLD_FLAG = 1e-6
"""``holding_residual`` above this fraction of the acceleration at zero torque is said in
``ContactSolution.message`` (the robot cannot be held still by its contacts and actuators)."""

PROXSUITE_DEFAULTS: dict[str, Any] = {"eps_abs": 1e-9, "eps_rel": 0.0, "max_iter": 10000}

_RECHECK: dict[str, Any] = {"eps_primal_inf": 1e-10, "max_iter": 2000}
"""Settings of the second, stricter solve when ProxSuite first reports a problem infeasible: its
default infeasibility test (eps_primal_inf = 1e-4 on the scaled problem) can be fooled by a thin
feasible set (seen on 1 of 195 random cases, where DAQP found a feasible optimum)."""


class ContactSolution:
    """Actuated torques of one contact-QP step and what they do.

    Attributes:
        tau: actuated torques Γ (k; N or N·m), always finite; within the torque limits.
        contact_forces: stacked λ(Γ) = λ₀ − K Γ of these torques (n_c; N, N·m; contact frames);
            NaN when the configuration was not finite or the contacts redundant.
        force: the task force of the torques: X_c (Γ − Γ_h) with ``hold=True`` (the force beyond
            holding — what ``force_desired`` asks for), X_c Γ with ``hold=False`` (m; N or N·m).
        force_desired: the force asked for, as given.
        status: a :mod:`wbc.control.solution` status: ``"solved"``, ``"infeasible"`` (cones and limits
            cannot hold together), ``"max_iter"``, ``"invalid_input"``, ``"solver_error"``.
        solver_status: ProxSuite's status name, ``"skipped"`` (the contact ideal satisfies every
            constraint; no solver was run), ``"active_set"`` (the warm-started active-set method
            alone found the verified optimum) or ``"not_run"``.
        iterations: ProxSuite's iterations, or the active-set rounds (0 when neither ran).
        solve_time: wall time of the ProxSuite solve (or of the active-set method), s.
        fallback: True when ``tau`` is not the QP optimum but the fallback (module doc).
        active_limits: indices of the torques at a limit (1e-9 relative).
        cone_margin: min over the cone rows of C λ − b (N; CoP rows scaled by 1/half-size): ≥ 0
            (to rounding) inside every cone, negative by how much the worst row is violated; +inf
            without any cone row.
        active_cones: indices of the cone rows that bind (C λ − b ≤ 1e-9 relative).
        holding_residual: ``ContactTerms.holding_residual`` (√kg·m/s²; > 0: cannot be held).
        damped: X_c was rank deficient; the warm start / fallback used the damped ideal.
        polished: the ProxSuite answer was refined to the exact optimum of its active set.
        message: one human-readable line on what happened.
        total_time: wall time of the whole ``solve`` (terms included), s.
    """

    __slots__ = (
        "tau",
        "contact_forces",
        "force",
        "force_desired",
        "status",
        "solver_status",
        "iterations",
        "solve_time",
        "fallback",
        "active_limits",
        "cone_margin",
        "active_cones",
        "holding_residual",
        "damped",
        "polished",
        "message",
        "total_time",
        "contacts",
    )

    def __init__(self, **kw):
        self.solver_status = "not_run"
        self.iterations = 0
        self.solve_time = 0.0
        self.fallback = False
        self.active_limits = np.zeros(0, dtype=int)
        self.active_cones = np.zeros(0, dtype=int)
        self.cone_margin = float("inf")
        self.holding_residual = 0.0
        self.damped = False
        self.polished = False
        self.message = ""
        self.total_time = 0.0
        self.contacts = ()
        for key, value in kw.items():
            setattr(self, key, value)

    def __repr__(self) -> str:
        fields = (
            "tau",
            "contact_forces",
            "force",
            "force_desired",
            "status",
            "solver_status",
            "iterations",
            "fallback",
            "cone_margin",
            "message",
        )
        return f"ContactSolution({', '.join(f'{n}={getattr(self, n)!r}' for n in fields)})"

    @property
    def success(self) -> bool:
        """True when ``tau`` is the QP optimum (``status == "solved"`` and no fallback)."""
        return self.status == _st.SOLVED and not self.fallback

    @property
    def force_error(self) -> float:
        """‖force − force_desired‖ (N or N·m)."""
        return float(np.linalg.norm(self.force - self.force_desired))

    def forces_by_contact(self) -> dict[str, np.ndarray]:
        """The contact forces per contact frame (3 or 6 components each)."""
        return {
            c.frame: f
            for c, f in zip(self.contacts, split_forces(self.contacts, self.contact_forces), strict=True)
        }


class ContactQPMatrices:
    """The unscaled QP (Q1) of one state: ½ Γᵀ H Γ + gᵀ Γ, G Γ ≤ u, lower ≤ Γ ≤ upper.

    Attributes: ``H`` (k × k), ``g`` (k), ``G`` (rows × k, cone rows in N), ``u`` (rows),
    ``lower``/``upper`` (k), ``eps`` (the absolute ε), ``ideal`` (Γ*, the unconstrained minimiser),
    ``offset`` (the constant that makes :meth:`objective` the value of (Q1)).
    """

    __slots__ = ("H", "g", "G", "u", "lower", "upper", "eps", "ideal", "offset")

    def __init__(self, H, g, G, u, lower, upper, eps, ideal, offset):
        self.H, self.g, self.G, self.u = H, g, G, u
        self.lower, self.upper, self.eps, self.ideal, self.offset = lower, upper, eps, ideal, offset

    def objective(self, tau) -> float:
        """The value of (Q1) at Γ (½ of it: ½ Γᵀ H Γ + gᵀ Γ + offset)."""
        tau = np.asarray(tau, dtype=float)
        return float(0.5 * tau @ self.H @ tau + self.g @ tau + self.offset)

    def violation(self, tau) -> float:
        """Largest violation of the box (N or N·m) and of the cone rows (N), ≥ 0."""
        tau = np.asarray(tau, dtype=float)
        box = max(float((self.lower - tau).max(initial=0.0)), float((tau - self.upper).max(initial=0.0)))
        cone = float((self.G @ tau - self.u).max(initial=0.0)) if self.G.size else 0.0
        return max(box, cone, 0.0)


def _absurd_size(ideal, tau0, lower, upper) -> str | None:
    """What is too large to send to a solver, said in words (None: nothing): the ideal torques
    beyond :data:`BACKEND_RATIO`, or Γ₀ beyond :data:`ABSURD_RATIO` x the largest finite torque
    limit (at least 1 N·m)."""
    finite = np.concatenate([np.abs(lower[np.isfinite(lower)]), np.abs(upper[np.isfinite(upper)])])
    scale = max(float(finite.max(initial=0.0)), 1.0)
    top = float(np.abs(ideal).max(initial=0.0))
    if top > BACKEND_RATIO * scale:
        return f"the contact ideal torques reach {top:.3g}, more than {BACKEND_RATIO:g} x the torque limits"
    if tau0 is not None and float(np.abs(tau0).max(initial=0.0)) > ABSURD_RATIO * scale:
        return f"tau0 reaches {float(np.abs(tau0).max()):.3g}, more than {ABSURD_RATIO:g} x the torque limits"
    return None


class ContactQPController(QPControllerBase):
    """Torque-limited QP with contact forces, friction cones and CoP limits (module doc).

    Build once per robot, task and contact set; call :meth:`solve` every control step (one
    persistent ProxSuite problem is kept between steps).

    Args:
        robot: the robot.
        task: the force task.
        contacts: the contacts held (a :class:`~wbc.model.contacts.Contact` or a sequence of them).
        torque_limits: None (the robot's limits, read at each step), a k-vector of symmetric
            limits or a ``(lower, upper)`` pair (N or N·m; ``lower ≤ 0 ≤ upper``; inf allowed).
        hold: add the holding torques Γ_h; the force asked for is then the force beyond holding.
        secondary_weight: ε of the internal-force term, relative to the primary's scale (> 0;
            default 1e-8; module doc).
        motion_weight: w, weight of the null-space acceleration energy relative to the task-force
            error (> 0; default 0.1; module doc).
        damping: damping of the ideal torques (warm start/fallback) when X_c is rank deficient.
        rcond: rank threshold of X_c.
        polish: refine ProxSuite's answer on its active set (default True).
        shortcut: with ``polish``, try the active-set method alone first, warm-started with the
            previous step's working set (default True); ProxSuite runs only when it does not
            settle on a verified optimum. ``False``: ProxSuite at every step where something binds.
        **proxsuite_settings: ProxSuite ``QP.settings`` attributes (on the scaled problem),
            e.g. ``eps_abs=1e-10, max_iter=200``; defaults eps_abs=1e-9, eps_rel=0,
            max_iter=10000.

    Raises:
        InvalidInputError: bad robot, task, contacts, limits, weights or an unknown setting.
    """

    def __init__(
        self,
        robot: Robot,
        task: Task,
        contacts,
        torque_limits=None,
        *,
        hold: bool = True,
        secondary_weight: float = DEFAULT_SECONDARY_WEIGHT,
        motion_weight: float = DEFAULT_MOTION_WEIGHT,
        damping: float = DEFAULT_DAMPING,
        rcond: float = DEFAULT_RCOND,
        polish: bool = True,
        shortcut: bool = True,
        **proxsuite_settings,
    ):
        check_robot_task(robot, task)
        self.robot, self.task = robot, task
        self.contacts = as_contacts(contacts)
        contact_frame_ids(robot, self.contacts)  # unknown or world-fixed frames raise
        self._limits = None
        if torque_limits is not None:
            self._limits = parse_torque_limits(torque_limits, robot.num_actuated)
        check_positive(
            secondary_weight=secondary_weight, motion_weight=motion_weight, damping=damping, rcond=rcond
        )
        self.hold = bool(hold)
        self.secondary_weight = float(secondary_weight)
        self.motion_weight = float(motion_weight)
        self.damping = float(damping)
        self.rcond = float(rcond)
        self.polish = bool(polish)
        self.shortcut = bool(shortcut)
        self._proxqp = import_proxsuite()
        self._settings = checked_proxsuite_settings(self._proxqp, proxsuite_settings, PROXSUITE_DEFAULTS)
        cmat, lower = stacked_cone(self.contacts)
        scale = cone_row_scale(self.contacts)
        self._cone = (cmat * scale[:, None], lower * scale)
        self._nc = sum(c.dim for c in self.contacts)
        self._limit_hits = None  # (lower, upper, lo, hi): the thresholds of _at_limits, cached
        self._qp = None
        self._work = None  # (row key, working set) of the last polished or active-set step

    def reset(self) -> None:
        """Forget the persistent ProxSuite problem (re-initialised at the next solve)."""
        self._qp = None
        self._work = None

    # ------------------------------------------------------------------ the problem
    def matrices(self, ct: ContactTerms, force, tau0=None) -> ContactQPMatrices:
        """The unscaled QP (Q1) at the state of ``ct`` (for inspection and independent checks).

        Raises:
            TaskBlockedError: Λ_t does not exist; RankDeficientError is not raised (the damped
                ideal is used as Γ* when X_c is rank deficient).
        """
        force = np.asarray(force, dtype=float)
        ideal, _ = self._ideal(ct, force, tau0)
        return self._matrices(ct, force, tau0, ideal)

    def _ideal(self, ct: ContactTerms, force, tau0) -> tuple[np.ndarray, bool]:
        try:
            tau = force_torques(ct, force, tau0, rcond=self.rcond)
            damped = False
        except (TaskBlockedError, RedundantContactsError):
            raise
        except RankDeficientError:
            tau = force_torques(ct, force, tau0, damping=self.damping)
            damped = True
        if self.hold:
            tau = tau + ct._holding[0]
        return tau, damped

    def _matrices(self, ct: ContactTerms, force, tau0, ideal) -> ContactQPMatrices:
        t = ct.terms
        k = self.robot.num_actuated
        r_c = ct._task_qr[0]
        P = ct._force_factor
        hold = ct._holding[0] if self.hold else np.zeros(k)
        target = r_c @ force + P @ hold
        m = P.shape[0]
        # H = PᵀP + w (Φ_c − PᵀP) + ε Φ, the secondary terms centred on the ideal Γ* (module doc)
        pp = P.T @ P
        w = self.motion_weight
        trace = float(np.sum(ct.normalised_singular_values**2)) if m else 1.0
        eps = self.secondary_weight * (trace if trace > 0 else 1.0)
        W = ct.constrained_actuated_inverse_inertia - pp
        W *= w
        W += eps * t.actuated_inverse_inertia
        H = pp + W
        H = 0.5 * (H + H.T)
        g = -(P.T @ target) - W @ ideal
        offset = 0.5 * float(target @ target) + 0.5 * float(ideal @ W @ ideal)
        cmat, lower_c = self._cone
        if cmat.shape[0]:
            G = cmat @ ct.contact_force_map
            u = cmat @ ct.contact_force_bias - lower_c
        else:
            G, u = np.zeros((0, k)), np.zeros(0)
        return ContactQPMatrices(H, g, G, u, self.torque_lower, self.torque_upper, eps, ideal, offset)

    # ------------------------------------------------------------------ the control step
    def solve(
        self,
        q: ArrayLike,
        v: ArrayLike | None,
        force: ArrayLike,
        tau0: ArrayLike | None = None,
        *,
        terms: ContactTerms | None = None,
    ) -> ContactSolution:
        """Actuated torques for one control step (module doc).

        Args:
            q: configuration (nq).
            v: velocity (nv; m/s, rad/s) or None for zero: enters λ₀ (Coriolis, J̇_c v) and Γ_h.
            force: desired task force F_d (m; N or N·m) — beyond holding when ``hold=True``.
            tau0: secondary torque Γ₀ (k; N or N·m), e.g. a posture spring; default zero.
            terms: the :class:`~wbc.dynamics.contact_terms.ContactTerms` at (q, v) if already computed.

        Returns:
            A :class:`ContactSolution` (always finite torques within the limits).

        Raises:
            InvalidInputError: wrong shapes or types, terms for another robot/task/contacts.
        """
        start = time.perf_counter()
        robot, task = self.robot, self.task
        k, m = robot.num_actuated, task.dim
        q, bad_q = as_vector(q, robot.nq, "q (configuration)")
        v, bad_v = (np.zeros(robot.nv), []) if v is None else as_vector(v, robot.nv, "v (velocity)")
        force, bad_f = as_vector(force, m, "force")
        tau0, bad_t = (None, []) if tau0 is None else as_vector(tau0, k, "tau0")
        if terms is not None and (
            not isinstance(terms, ContactTerms)
            or terms.robot is not robot
            or (terms.task is not task and terms.task != task)
            or (terms.contacts is not self.contacts and terms.contacts != self.contacts)
        ):
            raise InvalidInputError("terms were computed for another robot, task or contacts")
        lower, upper = self.torque_lower, self.torque_upper
        nc = self._nc
        if bad_q:
            tau = np.clip(np.zeros(k), lower, upper)
            return self._done(
                start,
                tau=tau,
                contact_forces=np.full(nc, np.nan),
                force=np.full(m, np.nan),
                force_desired=force.copy(),
                status=_st.INVALID_INPUT,
                fallback=True,
                message=non_finite_message([("q", bad_q), ("v", bad_v), ("force", bad_f), ("tau0", bad_t)])
                + "; fallback: zero torques",
            )
        bad = [("v", bad_v), ("force", bad_f), ("tau0", bad_t)]
        if bad_v or bad_f or bad_t:
            v = np.where(np.isfinite(v), v, 0.0)
            force = np.where(np.isfinite(force), force, 0.0)
            tau0 = None if tau0 is None else np.where(np.isfinite(tau0), tau0, 0.0)
        force_in = force.copy()
        try:
            ct = terms if terms is not None else compute_contact_terms(robot, q, task, self.contacts, v)
        except RedundantContactsError as exc:
            return self._degenerate(start, None, force_in, exc)
        try:
            ideal, damped = self._ideal(ct, force, tau0)
        except (TaskBlockedError, RedundantContactsError) as exc:
            return self._degenerate(
                start, None if isinstance(exc, RedundantContactsError) else ct, force_in, exc
            )
        if not np.isfinite(ideal).all():  # pragma: no cover - force_torques rescales
            ideal = np.zeros(k)
        if bad_v or bad_f or bad_t:
            tau = self._fallback_torques(ct, ideal, lower, upper)
            return self._finish(
                start,
                ct,
                tau,
                force_in,
                status=_st.INVALID_INPUT,
                fallback=True,
                damped=damped,
                message=non_finite_message(bad)
                + "; fallback torques (non-finite entries taken as 0; module doc)",
            )
        lam = ct.contact_forces(ideal)
        cmat, lower_c = self._cone
        tol = FEASIBILITY_TOL * max(1.0, float(np.abs(lam).max(initial=0.0)))
        gap = cmat @ lam - lower_c if cmat.shape[0] else None
        cone_ok = gap is None or float(gap.min()) >= -tol
        if not damped and cone_ok and (ideal <= upper).all() and (ideal >= lower).all():
            return self._finish(
                start,
                ct,
                ideal,
                force_in,
                status=_st.SOLVED,
                solver_status=SKIPPED,
                lam=lam,
                gap=(gap, tol),
                message="the contact ideal torques satisfy the "
                "limits and the cones: they are the QP optimum (solver not run)",
            )
        absurd = _absurd_size(ideal, tau0, lower, upper)
        if absurd is not None:
            # torques (or Γ₀) beyond 1e12 x the limits: the QP's terms overflow, a solver would
            # only run into its caps
            return self._finish(
                start,
                ct,
                self._fallback_torques(ct, ideal, lower, upper),
                force_in,
                status=_st.INVALID_INPUT,
                fallback=True,
                damped=damped,
                message=f"invalid input: {absurd}: the inputs are finite but too large for this "
                "configuration; fallback torques (module doc)",
            )
        mats = self._matrices(ct, force, tau0, ideal)
        if self.polish and self.shortcut and not damped:
            # the active-set refinement alone, from the previous step's working set (or the rows
            # the ideal torques violate): the exact optimum when its KKT conditions hold
            t_as = time.perf_counter()
            key = _row_key(mats)
            prev = self._work[1] if self._work is not None and self._work[0] == key else None
            start_from = "the previous step's active set"
            if prev is None:
                prev = _violated_rows(mats, ideal)
                start_from = "the rows the ideal torques violate"
            out = _polish(mats, ideal, np.zeros(0), mats.G.shape[0], initial=prev)
            if out is not None:
                self._work = (key, out[1])
                return self._finish(
                    start,
                    ct,
                    out[0],
                    force_in,
                    status=_st.SOLVED,
                    solver_status=ACTIVE_SET,
                    iterations=out[2],
                    solve_time=time.perf_counter() - t_as,
                    polished=True,
                    message="exact optimum of the active-set method warm-started "
                    f"with {start_from}, KKT verified (ProxSuite not run)",
                )
        tau, status, solver_status, iters, elapsed, polished, message = self._run(mats, ideal)
        if status != _st.SOLVED:
            tau = self._fallback_torques(ct, ideal, lower, upper)
            return self._finish(
                start,
                ct,
                tau,
                force_in,
                status=status,
                solver_status=solver_status,
                iterations=iters,
                solve_time=elapsed,
                fallback=True,
                damped=damped,
                message=message + "; fallback torques (module doc)",
            )
        if damped:
            message = (message + "; " if message else "") + "X_c is rank deficient: best effort"
        return self._finish(
            start,
            ct,
            tau,
            force_in,
            status=_st.SOLVED,
            solver_status=solver_status,
            iterations=iters,
            solve_time=elapsed,
            damped=damped,
            polished=polished,
            message=message,
        )

    # ------------------------------------------------------------------ ProxSuite
    def _run(self, mats: ContactQPMatrices, ideal: np.ndarray):
        proxqp = self._proxqp
        H, g, G, u, lower, upper = mats.H, mats.g, mats.G, mats.u, mats.lower, mats.upper
        k = g.size
        d = 1.0 / np.sqrt(np.maximum(H.diagonal(), 1e-300))
        x0 = np.minimum(np.maximum(ideal, lower), upper)
        c = float(np.abs(x0 / d).max(initial=0.0))
        if not 0.0 < c < np.inf:
            c = 1.0
        sd = c * d
        Hs = H * d * d[:, None]
        gs = g * d / c
        lb, ub = lower / sd, upper / sd
        n_in = G.shape[0]
        if n_in:
            Gs = G * sd
            norms = np.linalg.norm(Gs, axis=1)
            norms[norms == 0.0] = 1.0
            Gs /= norms[:, None]
            us = u / norms
            ls = np.full(n_in, -np.inf)
        else:
            Gs = us = ls = None
        qp = self._qp
        try:
            if qp is None or qp.model.dim != k or qp.model.n_in != n_in:
                qp = proxqp.dense.QP(k, 0, n_in, True)
                for key, value in self._settings.items():
                    setattr(qp.settings, key, value)
                qp.settings.initial_guess = proxqp.InitialGuess.WARM_START
                qp.init(Hs, gs, None, None, Gs, ls, us, lb, ub)
                self._qp = qp
            else:
                qp.update(Hs, gs, None, None, Gs, ls, us, lb, ub)
            t0 = time.perf_counter()
            qp.solve(x0 / sd, None, None)
            elapsed = time.perf_counter() - t0
        except (ValueError, RuntimeError, ArithmeticError, TypeError) as exc:
            self.reset()
            return (
                None,
                _st.SOLVER_ERROR,
                f"raised {type(exc).__name__}",
                0,
                0.0,
                False,
                f"ProxSuite raised {type(exc).__name__}: {exc}",
            )
        res = qp.results
        out = res.info.status
        iters = int(res.info.iter)
        if out == proxqp.QPSolverOutput.PROXQP_PRIMAL_INFEASIBLE:
            # confirm with a fresh, stricter solve (module doc of _RECHECK)
            strict = proxqp.dense.QP(k, 0, n_in, True)
            for key, value in {**self._settings, **_RECHECK}.items():
                setattr(strict.settings, key, value)
            strict.settings.initial_guess = proxqp.InitialGuess.WARM_START
            t0 = time.perf_counter()
            try:
                strict.init(Hs, gs, None, None, Gs, ls, us, lb, ub)
                strict.solve(x0 / sd, None, None)
            except (ValueError, RuntimeError, ArithmeticError, TypeError):
                strict = None
            elapsed += time.perf_counter() - t0
            if strict is not None and strict.results.info.status == proxqp.QPSolverOutput.PROXQP_SOLVED:
                res, out = strict.results, strict.results.info.status
                iters += int(res.info.iter)
                self.reset()  # the persistent QP was left in its infeasible state
        status, name, message = proxsuite_status(
            proxqp,
            qp,
            out,
            "infeasible: the contact cones and the torque limits cannot hold "
            "together (the robot would slip, tip or fall)",
        )
        if status != _st.SOLVED:
            self.reset()
            return None, status, name, iters, elapsed, False, message
        z = np.array(res.x)
        if not np.isfinite(z).all():
            self.reset()
            return (
                None,
                _st.SOLVER_ERROR,
                name,
                iters,
                elapsed,
                False,
                "ProxSuite reported success but no finite x",
            )
        tau = np.minimum(np.maximum(z * sd, lower), upper)
        polished = False
        if self.polish:
            duals = np.array(res.z) if res.z is not None else np.zeros(0)
            better = _polish(mats, tau, duals, n_in)
            if better is not None:
                tau, polished = better[0], True
                self._work = (_row_key(mats), better[1])
        if not polished:
            worst = mats.violation(tau)
            message = (
                f"ProxSuite's answer (not polished: no verified active set); largest "
                f"constraint violation {worst:.3g} N"
            )
        return tau, status, name, iters, elapsed, polished, message

    # ------------------------------------------------------------------ results and fallbacks
    def _fallback_torques(self, ct, ideal, lower, upper) -> np.ndarray:
        hold = ct._holding[0] if self.hold else np.zeros_like(ideal)
        if np.all(hold >= lower) and np.all(hold <= upper):
            step = ideal - hold
            with np.errstate(divide="ignore", invalid="ignore"):
                ratio = np.where(
                    step > 0, (upper - hold) / step, np.where(step < 0, (lower - hold) / step, np.inf)
                )
            alpha = min(1.0, float(np.min(ratio, initial=np.inf)))
            tau = hold + max(alpha, 0.0) * step
        else:
            tau = scale_into(ideal, lower, upper)
        return np.minimum(np.maximum(np.where(np.isfinite(tau), tau, 0.0), lower), upper)

    def _degenerate(self, start, ct, force, exc) -> ContactSolution:
        k, m = self.robot.num_actuated, self.task.dim
        nc = sum(c.dim for c in self.contacts)
        lower, upper = self.torque_lower, self.torque_upper
        if ct is not None and self.hold:
            tau = np.minimum(np.maximum(ct._holding[0], lower), upper)
        else:
            tau = np.minimum(np.maximum(np.zeros(k), lower), upper)
        if ct is None:
            return self._done(
                start,
                tau=tau,
                contact_forces=np.full(nc, np.nan),
                force=np.full(m, np.nan),
                force_desired=force,
                status=_st.SOLVER_ERROR,
                fallback=True,
                message=f"{exc}; fallback: zero torques",
            )
        return self._finish(
            start,
            ct,
            tau,
            force,
            status=_st.SOLVER_ERROR,
            fallback=True,
            message=f"{exc}; fallback: the holding torques clipped into the limits",
        )

    def _finish(
        self, start, ct: ContactTerms, tau, force_desired, *, lam=None, gap=None, **kw
    ) -> ContactSolution:
        lam = ct.contact_forces(tau) if lam is None else lam
        lower, upper = self.torque_lower, self.torque_upper
        applied = tau - ct._holding[0] if self.hold else tau
        force = ct.produced_force(applied)
        cmat, lower_c = self._cone
        if cmat.shape[0]:
            if gap is None:  # (gap, tol) of these λ when the caller has them
                gap = (cmat @ lam - lower_c, FEASIBILITY_TOL * max(1.0, float(np.abs(lam).max(initial=0.0))))
            gap, tol = gap
            margin = float(gap.min())
            active_cones = (gap <= tol).nonzero()[0]
        else:
            margin, active_cones = float("inf"), np.zeros(0, dtype=int)
        hits = self._limit_hits
        if hits is None or hits[0] is not lower or hits[1] is not upper:
            hits = self._limit_hits = (lower, upper, *limit_thresholds(lower, upper))
        active = ((tau <= hits[2]) | (tau >= hits[3])).nonzero()[0]
        residual = float(ct.holding_residual)
        if self.hold and residual > HOLD_FLAG * max(ct.unheld_acceleration_norm, 1e-300):
            note = (
                f"the contacts and actuators cannot hold the robot still (holding_residual "
                f"{residual:.3g} of {ct.unheld_acceleration_norm:.3g} √kg·m/s² at zero torque)"
            )
            kw["message"] = f"{kw['message']}; {note}" if kw.get("message") else note
        return self._done(
            start,
            tau=tau,
            contact_forces=lam,
            force=force,
            force_desired=force_desired,
            cone_margin=margin,
            active_cones=active_cones,
            active_limits=active,
            holding_residual=residual,
            **kw,
        )

    def _done(self, start, **kw) -> ContactSolution:
        return ContactSolution(contacts=self.contacts, total_time=time.perf_counter() - start, **kw)


def _polish(mats: ContactQPMatrices, tau, duals, n_in, max_rounds: int = 30, initial=None):
    """The exact optimum by an active-set refinement started at ProxSuite's active set, or None.

    Every constraint is written aᵢᵀ Γ ≤ βᵢ (cone rows G Γ ≤ u, Γ ≤ upper, −Γ ≤ −lower). The first
    working set holds the rows with a positive ProxSuite multiplier or at their bound (1e-7
    relative). Each round solves min ½ Γᵀ H Γ + gᵀ Γ with the working rows as equalities (one KKT
    system; least squares when rows are dependent), then drops the row with the most negative
    multiplier, or else adds the most violated row; it stops when the KKT conditions hold —
    primal feasible (1e-9 relative), multipliers ≥ 0 (1e-9 of the largest), stationary (1e-8
    relative) — and returns (Γ, working set, rounds): Γ is the exact optimum of the convex QP.
    None if it does not settle within ``max_rounds``. ``initial`` (a set of row indices) replaces
    the first working set (the controller passes the previous step's, without ProxSuite).
    """
    H, g, G, u, lower, upper = mats.H, mats.g, mats.G, mats.u, mats.lower, mats.upper
    k = g.size
    fin_u, fin_l = np.flatnonzero(np.isfinite(upper)), np.flatnonzero(np.isfinite(lower))
    eye = np.eye(k)
    a_all = np.vstack((G, eye[fin_u], -eye[fin_l]))
    b_all = np.concatenate((u, upper[fin_u], -lower[fin_l]))
    scale_t = max(1.0, float(np.abs(tau).max(initial=0.0)))
    row_scale = np.maximum(np.abs(a_all).sum(axis=1) * scale_t, np.abs(b_all))
    row_scale = np.maximum(row_scale, 1.0)
    zin = duals[:n_in] if duals.size >= n_in else np.zeros(n_in)
    zbox = duals[n_in : n_in + k] if duals.size >= n_in + k else np.zeros(k)
    z_all = np.concatenate((zin, np.maximum(zbox[fin_u], 0.0), np.maximum(-zbox[fin_l], 0.0)))
    gap = b_all - a_all @ tau
    if initial is None:
        work = set(np.flatnonzero((z_all > 1e-12) | (gap <= 1e-7 * row_scale)).tolist())
    else:
        work = {int(i) for i in initial if 0 <= i < b_all.size}
    gscale = max(1.0, float(np.abs(g).max(initial=0.0)))
    try:
        lh = linalg.cholesky_lower(H)
    except linalg.NotPositiveDefinite:
        lh = None
    x_free = mats.ideal if lh is None else linalg.cho_solve(lh, -g)  # the unconstrained minimiser
    exact = False  # True: this round's KKT system by least squares (after a Schur round failed)
    for rounds in range(1, max_rounds + 1):
        idx = np.array(sorted(work), dtype=int)
        na = idx.size
        if na == 0:
            if lh is None:
                return None
            x, mult = x_free, np.zeros(0)
        else:
            x, mult = _kkt(H, g, None if exact else lh, x_free, a_all[idx], b_all[idx])
        if not np.isfinite(x).all():
            if not exact:
                exact = True
                continue
            return None
        if na:
            mtol = 1e-9 * max(float(np.abs(mult).max()), 1e-300)
            worst = int(np.argmin(mult))
            if mult[worst] >= -mtol and mult[worst] < 0 and lh is not None:
                # a wrong-sign multiplier below the relative tolerance still matters when its row
                # holds x along the flat ε-directions of H: the first-order move of x on dropping
                # it, H⁻¹ aᵢ μᵢ, decides (largest move first)
                neg = np.flatnonzero(mult < 0)
                move = np.abs(linalg.cho_solve(lh, a_all[idx[neg]].T * mult[neg])).max(axis=0)
                worst = int(neg[np.argmax(move)])
                if move.max() <= 1e-9 * max(1.0, float(np.abs(x).max())):
                    worst = -1
            if worst >= 0 and mult[worst] < 0 and (mult[worst] < -mtol or lh is not None):
                work.discard(int(idx[worst]))
                exact = False
                continue
        viol = (a_all @ x - b_all) / row_scale
        worst = int(np.argmax(viol)) if viol.size else -1
        if viol.size and viol[worst] > FEASIBILITY_TOL:
            if worst in work:  # a held row violated: the solve was inaccurate
                if not exact:
                    exact = True
                    continue
                return None
            work.add(worst)
            exact = False
            continue
        grad = H @ x + g + (a_all[idx].T @ mult if na else 0.0)
        if float(np.abs(grad).max()) > 1e-8 * max(gscale, float(np.abs(H @ x).max())):
            if not exact:
                exact = True
                continue
            return None
        return np.minimum(np.maximum(x, lower), upper), work, rounds
    return None


def _row_key(mats: ContactQPMatrices) -> tuple:
    """What the row indices of :func:`_polish` depend on: cone rows and finite bounds."""
    return (mats.G.shape[0], np.isfinite(mats.upper).tobytes(), np.isfinite(mats.lower).tobytes())


def _violated_rows(mats: ContactQPMatrices, tau) -> set:
    """Row indices (as in :func:`_polish`) of the constraints ``tau`` violates."""
    fin_u, fin_l = np.isfinite(mats.upper), np.isfinite(mats.lower)
    n_in = mats.G.shape[0]
    gap_c = mats.G @ tau - mats.u if n_in else np.zeros(0)
    hi = (tau - mats.upper)[fin_u]
    lo = (mats.lower - tau)[fin_l]
    return set(np.flatnonzero(np.concatenate((gap_c, hi, lo)) > 0).tolist())


def _kkt(H, g, lh, x_free, A, b):
    """(x, μ) of min ½ xᵀHx + gᵀx s.t. A x = b: by the Schur complement S = A H⁻¹ Aᵀ = YᵀY
    (Y = L_H⁻¹ Aᵀ) when S is well conditioned — S μ = A x_free − b, x = x_free − L_H⁻ᵀ Y μ, plus one
    step of iterative refinement —, else (dependent rows, or ``lh`` None) the least-squares solution
    of the full KKT system (minimum-norm μ)."""
    if lh is not None:
        y = linalg.tri_solve(lh, A.T, lower=True)
        try:
            ls = linalg.cholesky_lower(y.T @ y)
            if linalg.triangular_rcond(ls, lower=True) > 1e-7:
                mult = linalg.cho_solve(ls, A @ x_free - b)
                x = x_free - linalg.tri_solve(lh, y @ mult, lower=True, trans=True)
                # one step of iterative refinement on the KKT residual (same factors)
                r1 = -g - H @ x - A.T @ mult
                r2 = b - A @ x
                dfree = linalg.cho_solve(lh, r1)
                dmult = linalg.cho_solve(ls, A @ dfree - r2)
                x = x + dfree - linalg.tri_solve(lh, y @ dmult, lower=True, trans=True)
                return x, mult + dmult
        except linalg.NotPositiveDefinite:
            pass
    k, na = g.size, b.size
    kkt = np.zeros((k + na, k + na))
    kkt[:k, :k] = H
    kkt[:k, k:] = A.T
    kkt[k:, :k] = A
    sol, *_ = np.linalg.lstsq(kkt, np.concatenate((-g, b)), rcond=1e-14)
    return sol[:k], sol[k:]
