"""The contact QP (Q1) of one state: its matrices in the actuated torques alone.

The problem
-----------
Decision variables of the whole-body problem: q̈ (nv), Γ (k) and the contact forces λ (n_c), with
the dynamics and contact equalities (C1)–(C2) of :mod:`wbc.dynamics.contact_terms`. When the
stacked contact Jacobian J_c has full row rank (checked: else ``RedundantContactsError``) those
equalities have exactly one solution (q̈, λ) for every Γ — λ(Γ) = λ₀ − K Γ (C3) and q̈(Γ) (C4) — so
both are eliminated exactly and the QP is solved in Γ alone (k variables; the answer is that of
the dense (q̈, Γ, λ) problem). With Γ* the contact ideal torques (C11,
:mod:`wbc.control.contact_mappings`)::

    minimise    ‖X_c (Γ − Γ_h) − F_d‖²_{Λ_t⁻¹}                                   (task force)
                + w ‖q̈(Γ) − q̈(Γ*)‖²_A − w ‖X_c (Γ − Γ*)‖²_{Λ_t⁻¹}               (null-space motion)
                + ε ‖Γ − Γ*‖²_Φ                                                  (internal forces)   (Q1)
    subject to  τ_min ≤ Γ ≤ τ_max                                   (torque limits, a box)
                C (λ₀ − K Γ) ≥ b                                    (contact cones, C Λ ≥ b)

(with ``hold=False`` Γ_h is taken as 0). X_c = Λ_t J A_c⁻¹ Sᵀ is the force the torques produce at
the task frame with the contacts held (C6) and Λ_t⁻¹ = J A_c⁻¹ Jᵀ the metric of the free-floating
QP (:mod:`wbc.control.qp`) with A⁻¹ → A_c⁻¹: ‖·‖_{Λ_t⁻¹} is the task-acceleration error weighted
by the task inertia. (C, b) = :func:`wbc.model.contacts.stacked_cone` (unilateral normal force ≥
``min_normal_force``, the inscribed friction pyramid, for surface contacts the CoP rectangle and
the twisting-moment rows of the sole's contact wrench cone; a grasp has none), rows scaled to N by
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
mapping's tie-break with δ = ε/w; Γ* has the internal-force part of Γ_h + Γ₀).

Why not the force alone (a lexicographic primary): when torque limits bind, the force-optimal set
is reached by accelerating the whole body, which in closed loop throws the robot around. w is the
trade-off, stated: smaller w buys force with motion, larger w approaches Gauss's principle
(w → ∞: min ‖q̈ − q̈*‖_A). When only cones bind and the internal forces can fix them, the force
and the motion are kept (to ~ε). When they cannot — the ideal's motion itself needs more friction
than the soles have — the motion changes and force is traded at w. docs/contacts.md has the
measured trade-off on the standing humanoid.

Every term vanishes at Γ*, so for all w, ε > 0 Γ* is the unconstrained minimiser: when Γ* is
within the limits and the cones (to 1e-9 relative) the controller returns it as it is
(``solver_status="skipped"``): then the QP equals the contact ideal exactly.

Matrices
--------
With C = U_C R_C (QR, :mod:`wbc.dynamics.contact_terms`) ‖X_c Γ' − F‖_{Λ_t⁻¹} = ‖P Γ' − R_C F‖; in
½ Γᵀ H Γ + gᵀ Γ form H = Pᵀ P + W, W = w (Φ_c − Pᵀ P) + ε Φ (positive definite),
g = −Pᵀ (R_C F_d + P Γ_h) − W Γ*. ε is relative to the primary's scale in y = L_M⁻¹ Γ (whose
eigenvalues are in [0, 1]), as in :mod:`wbc.control.qp`; w needs no scale (same unit as the
primary). H has eigenvalues ~ε of its largest along the internal-force torques only, which makes
the answer unique to ~1e-8 relative whatever the solver (docs/contacts.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from wbc.control.optimality import OptimalityCheck, qp_kkt
from wbc.control.qp_common import ABSURD_RATIO, BACKEND_RATIO
from wbc.dynamics.contact_terms import ContactTerms

__all__ = [
    "DEFAULT_MOTION_WEIGHT",
    "DEFAULT_SECONDARY_WEIGHT",
    "FEASIBILITY_TOL",
    "ContactQPMatrices",
    "ScaledContactQP",
    "absurd_size",
    "contact_qp_matrices",
    "scaled_contact_qp",
]

DEFAULT_SECONDARY_WEIGHT = 1e-8
"""ε of the internal-force term ε ‖Γ − Γ*‖²_Φ, relative to the primary's scale (as :mod:`wbc.control.qp`)."""

DEFAULT_MOTION_WEIGHT = 0.1
"""w: weight of the acceleration energy the torques cause outside the task (the null-space motion),
relative to the task-force error (both in the same unit: A-weighted acceleration energy); module doc."""

FEASIBILITY_TOL = 1e-9
"""Relative tolerance of the constraint checks (box: of the largest finite limit; cones: of the
largest contact-force component, N)."""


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

    def check(self, tau, tol: float, *, force_residual: float = float("nan")) -> OptimalityCheck:
        """The KKT conditions of (Q1) at Γ (:func:`wbc.control.optimality.qp_kkt`)."""
        return qp_kkt(
            self.H, self.g, self.G, self.u, self.lower, self.upper, tau, tol, force_residual=force_residual
        )


def contact_qp_matrices(
    ct: ContactTerms,
    force: np.ndarray,
    ideal: np.ndarray,
    *,
    cone: tuple[np.ndarray, np.ndarray],
    lower: np.ndarray,
    upper: np.ndarray,
    hold: bool,
    motion_weight: float,
    secondary_weight: float,
) -> ContactQPMatrices:
    """The matrices of (Q1) at the state of ``ct`` (module doc, "Matrices").

    Args:
        ct: the contact terms of the state.
        force: the desired task force F_d (m; N or N·m), beyond holding when ``hold``.
        ideal: Γ*, the contact ideal torques of F_d (and Γ₀), holding included when ``hold``.
        cone: (C, b), the stacked cone rows scaled to N (:func:`wbc.model.contacts.cone_row_scale`).
        lower, upper: the torque limits (k; N or N·m).
        hold: the force is beyond the holding torques Γ_h.
        motion_weight: w; secondary_weight: ε relative to the primary's scale.
    """
    t = ct.terms
    k = t.robot.num_actuated
    r_c = ct._task_qr[0]
    P = ct._force_factor
    hold_tau = ct._holding[0] if hold else np.zeros(k)
    target = r_c @ force + P @ hold_tau
    m = P.shape[0]
    # H = PᵀP + w (Φ_c − PᵀP) + ε Φ, the secondary terms centred on the ideal Γ* (module doc)
    pp = P.T @ P
    trace = float(np.sum(ct.normalised_singular_values**2)) if m else 1.0
    eps = secondary_weight * (trace if trace > 0 else 1.0)
    W = ct.constrained_actuated_inverse_inertia - pp
    W *= motion_weight
    W += eps * t.actuated_inverse_inertia
    H = pp + W
    H = 0.5 * (H + H.T)
    g = -(P.T @ target) - W @ ideal
    offset = 0.5 * float(target @ target) + 0.5 * float(ideal @ W @ ideal)
    cmat, lower_c = cone
    if cmat.shape[0]:
        G = cmat @ ct.contact_force_map
        u = cmat @ ct.contact_force_bias - lower_c
    else:
        G, u = np.zeros((0, k)), np.zeros(0)
    return ContactQPMatrices(H, g, G, u, lower, upper, eps, ideal, offset)


@dataclass(slots=True)
class ScaledContactQP:
    """(Q1) as ProxSuite sees it: Jacobi-scaled, Γ = c · d ∘ z = ``sd`` ∘ z, cone rows of unit norm.

    d_i = H_ii^{-1/2} gives a unit-diagonal Hessian and c, the magnitude of the warm start, O(1)
    variables (as :class:`wbc.control.qp_problem.ScaledQP`).

    Attributes:
        sd: c · d, the scaled variable's unit per torque (k; N or N·m).
        H, g: Hessian and gradient of ½ zᵀ H z + gᵀ z.
        G, lower_g, upper_g: the cone rows lower_g ≤ G z ≤ upper_g (lower_g = −inf), or all None
            without any cone row.
        lb, ub: the torque limits in z (±inf kept).
        z0: the warm start: the ideal torques clipped into the limits, in z.
    """

    sd: np.ndarray
    H: np.ndarray
    g: np.ndarray
    G: np.ndarray | None
    lower_g: np.ndarray | None
    upper_g: np.ndarray | None
    lb: np.ndarray
    ub: np.ndarray
    z0: np.ndarray


def scaled_contact_qp(mats: ContactQPMatrices, ideal: np.ndarray) -> ScaledContactQP:
    """The scaled form of ``mats`` (:class:`ScaledContactQP`), warm-started at ``ideal`` clipped
    into the limits."""
    H, g, G, u, lower, upper = mats.H, mats.g, mats.G, mats.u, mats.lower, mats.upper
    d = 1.0 / np.sqrt(np.maximum(H.diagonal(), 1e-300))
    x0 = np.minimum(np.maximum(ideal, lower), upper)
    c = float(np.abs(x0 / d).max(initial=0.0))
    if not 0.0 < c < np.inf:
        c = 1.0
    sd = c * d
    n_in = G.shape[0]
    if n_in:
        Gs = G * sd
        norms = np.linalg.norm(Gs, axis=1)
        norms[norms == 0.0] = 1.0
        Gs /= norms[:, None]
        us, ls = u / norms, np.full(n_in, -np.inf)
    else:
        Gs = us = ls = None
    return ScaledContactQP(sd, H * d * d[:, None], g * d / c, Gs, ls, us, lower / sd, upper / sd, x0 / sd)


def absurd_size(ideal, tau0, lower, upper) -> str | None:
    """What is too large to send to a solver, said in words (None: nothing): the ideal torques
    beyond :data:`~wbc.control.qp_common.BACKEND_RATIO`, or Γ₀ beyond
    :data:`~wbc.control.qp_common.ABSURD_RATIO` x the largest finite torque limit (at least 1 N·m)."""
    finite = np.concatenate([np.abs(lower[np.isfinite(lower)]), np.abs(upper[np.isfinite(upper)])])
    scale = max(float(finite.max(initial=0.0)), 1.0)
    top = float(np.abs(ideal).max(initial=0.0))
    if top > BACKEND_RATIO * scale:
        return f"the contact ideal torques reach {top:.3g}, more than {BACKEND_RATIO:g} x the torque limits"
    if tau0 is not None and float(np.abs(tau0).max(initial=0.0)) > ABSURD_RATIO * scale:
        return f"tau0 reaches {float(np.abs(tau0).max()):.3g}, more than {ABSURD_RATIO:g} x the torque limits"
    return None
