"""Holding and task torques under contacts: the least-ΓᵀΦΓ torques that hold the robot still, and
those that give the task frame the motion of a force (the solves with B̃⁺).

Part of the contact-consistent terms (:mod:`wbc.dynamics.contact_terms` has the equations C1–C10
and the notation; this module reads the projection of
:class:`~wbc.dynamics.contact_projection.ContactProjection` and the task terms of
:class:`~wbc.dynamics.contact_task.ContactTaskTerms`).

Holding torques
---------------
The torques that cancel the acceleration the constrained dynamics gets from h (gravity, Coriolis):
A_c⁻¹ (Sᵀ Γ − h) = 0 ⇔ N_cᵀ (Sᵀ Γ − h) = 0 ⇔ B Γ = r (C7; L⁻ᵀ is invertible and Q_⊥ has
orthonormal columns). Among the solutions (they differ by internal-force torques, the null space of
B: they change λ but not q̈) Γ_h has the least Γᵀ Φ Γ: y_h = B̃⁺ r, Γ_h = L_M y_h (minimum-norm
least squares). With the passive coordinates first B̃ = Q_⊥,aᵀ, so B̃ B̃ᵀ = I − Q_⊥,bᵀ Q_⊥,b and
(Woodbury) y_h = ĥ_⊥,a − Q₁,a Q₁,bᵀ G_b⁻¹ ĥ_⊥,b with G_b = Q₁,b Q₁,bᵀ (6 × 6 for a free flyer);
else, or when G_b is ill-conditioned (cond(B̃) > 1e4), a QR of B̃ᵀ.
When B̃ lacks full row rank (one point contact: the contacts and the actuators
cannot hold the robot) Γ_h is the least-squares solution and ``holding_residual`` =
‖B Γ_h − r‖ = ‖q̈‖_A (the A-metric norm of the acceleration left, √(q̈ᵀ A q̈), √kg·m/s²; at v = 0)
is > 0.

Task torques
------------
The same solve, with the right-hand side C = Q_⊥ᵀ Ĵ (whitened: Ĵ_⊥ = P_⊥ Ĵ) in place of r, gives
E = B̃⁺ C (``consistent_task_map``, k × m): L_M E F is the least-Γᵀ Φ Γ torque whose constrained
acceleration is (closest in the A-metric to) A_c⁻¹ Jᵀ F, the motion of the force F applied at the
task frame. It is the task part of the contact ideal mapping with the constrained weight (C11–C13,
:mod:`wbc.control.contact_mappings`); D_cᵀ E = Cᵀ P_B̃ C (= Λ_t⁻¹ when B̃ has full row rank) is its m × m
system (``_consistent_gram``). Computed together with Γ_h: 1 + m columns, one 6 × 6 Cholesky.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg.lapack import dgeqrf, dorgqr

from wbc.dynamics.contact_task import ContactTaskTerms
from wbc.dynamics.task_terms import cached_property
from wbc.util import linalg

HOLD_RCOND = 1e-10
"""Relative singular-value threshold of the minimum-norm least-squares solve of the holding torques
(directions of B̃ weaker than this are not held; they show in ``holding_residual``)."""


_HOLD_FAST_RCOND = 1e-4
"""rcond of the Cholesky factor of G_b = Q₁,b Q₁,bᵀ above which the holding torques take the
Woodbury shortcut (cond(B̃) < 1e4); below it the QR of B̃ᵀ (no squared condition number)."""


class ContactHoldingTerms(ContactTaskTerms):
    """The holding and task torques under contacts (the module doc; a base of
    :class:`~wbc.dynamics.contact_terms.ContactTerms`)."""

    _pinv_fast: bool = False
    """``_pinv`` took the Woodbury path: B̃ has full row rank (cond(B̃) ≲ 1e4); set on the instance
    by ``_pinv`` or by the compiled contact core."""

    @cached_property
    def mass_normalised_actuation(self) -> np.ndarray:
        """B̃ = B L_M, (nv − n_c) × k (torques in the coordinates y = L_M⁻¹ Γ, ‖y‖² = ΓᵀΦΓ);
        Q_⊥,aᵀ with the passive coordinates first."""
        if self._fast:
            return self._q_perp[self._nb :].T.copy()
        return self.constrained_actuation @ self.terms.actuated_inertia_cholesky

    # ---------------------------------------------------------------- B̃⁺ [r, C] and what it gives
    @cached_property
    def _pinv(self) -> tuple[np.ndarray, np.ndarray, float]:
        """(y_h, E, residual): B̃⁺ [r, C] in one solve — y_h = B̃⁺ r (the holding torques,
        Γ_h = L_M y_h) and E = B̃⁺ C (k × m, the least-norm y whose constrained acceleration is
        that of a unit task force, module doc) — and ‖B̃ y_h − r‖.

        Both right-hand sides are given in whitened coordinates by Q_⊥ [r, C] = [ĥ_⊥, Ĵ_⊥] =
        P_⊥ [ĥ, Ĵ] (``_projected``). With the passive coordinates first, B̃ = Q_⊥,aᵀ and B̃ B̃ᵀ =
        I − Q_⊥,bᵀ Q_⊥,b, so (Woodbury, with G_b = Q₁,b Q₁,bᵀ = I − Q_⊥,b Q_⊥,bᵀ, n_b × n_b) the
        minimum-norm solution of B̃ y = w for x = Q_⊥ w is y = x_a − Q₁,a Q₁,bᵀ G_b⁻¹ x_b — one
        6 × 6 Cholesky factorisation for all 1 + m columns. B̃ has full row rank iff G_b is
        invertible (cond(G_b) = cond(B̃)²). When G_b is ill-conditioned, or otherwise, B̃ᵀ = Q R
        (QR) and y = Q R⁻ᵀ w when R is well conditioned, else an SVD-based least squares with the
        relative threshold HOLD_RCOND (B̃⁺ truncated).
        """
        j_perp, h_perp, _, both = self._projected  # both = [Ĵ_⊥, ĥ_⊥]
        nb, nc = self._nb, self.num_rows
        m = j_perp.shape[1]
        if self._fast and nc and nb <= nc:
            q1 = self._qr[0]
            q1b, q1a = q1[:nb], q1[nb:]
            y = both[nb:]  # a view: replaced by a new array below (never written)
            ok = True
            if nb:
                try:
                    lg = linalg.cholesky_lower(q1b @ q1b.T)
                    ok = linalg.triangular_rcond(lg, lower=True) > _HOLD_FAST_RCOND
                except linalg.NotPositiveDefinite:
                    ok = False
                if ok:
                    y = y - q1a @ (q1b.T @ linalg.cho_solve(lg, both[:nb]))
            else:
                y = y.copy()
            if ok:
                e = np.empty(self.robot.nv)
                e[:nb] = 0.0
                e[nb:] = y[:, -1]
                e -= self._whitened[0]
                self._pinv_fast = True
                return y[:, -1], y[:, :-1], float(np.linalg.norm(self._perp(e)))
        b_tilde = self.mass_normalised_actuation
        k = self.robot.num_actuated
        if b_tilde.size == 0:
            r = self._q_perp.T @ h_perp
            return np.zeros(k), np.zeros((k, m)), float(np.linalg.norm(r))
        rhs = self._q_perp.T @ both  # [C, r]
        p = b_tilde.shape[0]
        if p <= k:
            qr, tau, _, info = dgeqrf(b_tilde.T)
            rr = qr[:p, :p]  # only its upper triangle is read (R of the QR)
            if (
                info == 0
                and np.abs(rr.diagonal()).min() > 0
                and linalg.triangular_rcond(rr, lower=False) > 1e3 * HOLD_RCOND
            ):
                q, _, info = dorgqr(qr, tau)
                y = q @ linalg.tri_solve(rr, rhs, lower=False, trans=True)
                return y[:, -1], y[:, :-1], float(np.linalg.norm(b_tilde @ y[:, -1] - rhs[:, -1]))
        y, *_ = np.linalg.lstsq(b_tilde, rhs, rcond=HOLD_RCOND)
        return y[:, -1], y[:, :-1], float(np.linalg.norm(b_tilde @ y[:, -1] - rhs[:, -1]))

    @cached_property
    def _holding(self) -> tuple[np.ndarray, float]:
        """(Γ_h, residual): Γ_h = L_M y_h with y_h = B̃⁺ r (``_pinv``)."""
        y_h, _, residual = self._pinv
        return self.terms.actuated_inertia_cholesky @ y_h, residual

    @cached_property
    def consistent_task_map(self) -> np.ndarray:
        """E = B̃⁺ C, k × m (in y = L_M⁻¹ Γ): L_M E F is the least-ΓᵀΦΓ torque whose constrained
        acceleration is closest (A-metric) to A_c⁻¹ Jᵀ F, that of the force F applied at the task
        frame (equal to it when B̃ has full row rank: the robot can be held); D_cᵀ E = Cᵀ P_B̃ C
        (= Λ_t⁻¹ then). The task part of the contact ideal mapping (C11,
        :mod:`wbc.control.contact_mappings`)."""
        return self._pinv[1]

    @cached_property
    def _consistent_gram(self) -> tuple[np.ndarray | None, float, np.ndarray | None]:
        """(L, rcond, N) for solves with D_cᵀ E = L Lᵀ (m × m). N = R_C⁻ᵀ D_cᵀ E R_C⁻¹ = U_Cᵀ P_B̃ U_C
        has its eigenvalues in [0, 1] — the squared cosines of the principal angles between the
        task accelerations Q_⊥ C and the accelerations the torques can cause, Q_⊥ B̃ — and rcond
        is the rcond estimate of its Cholesky factor L_N (scale free); L = R_Cᵀ L_N. When the
        Woodbury path of ``_pinv`` was taken (``_pinv_fast``: B̃ of full row rank, the robot can be held)
        N = I, D_cᵀ E = Λ_t⁻¹, rcond = 1 and L is the Cholesky factor of the computed D_cᵀ E.
        L is None when the factorisation fails.

        Raises:
            TaskBlockedError: Λ_t does not exist.
        """
        self._check_task()
        me = self.actuated_task_map.T @ self.consistent_task_map
        if self._pinv_fast:  # (set by consistent_task_map above)
            try:  # (potrf reads one triangle: no symmetrisation needed)
                return linalg.cholesky_lower(me), 1.0, None
            except linalg.NotPositiveDefinite:  # pragma: no cover - D_cᵀE = Λ_t⁻¹ ≻ 0 here
                pass
        me += me.T
        me *= 0.5
        r_c = self._task_qr[0]
        a = linalg.tri_solve(r_c, me, lower=False, trans=True)
        n = linalg.tri_solve(r_c, a.T, lower=False, trans=True)
        n += n.T
        n *= 0.5
        try:
            ln = linalg.cholesky_lower(n)
        except linalg.NotPositiveDefinite:
            return None, 0.0, n
        return r_c.T @ ln, linalg.triangular_rcond(ln, lower=True), n

    @property
    def holding_torques(self) -> np.ndarray:
        """Γ_h (k; N or N·m): the least-ΓᵀΦΓ torques with A_c⁻¹ (SᵀΓ − h) = 0 (module doc); the
        least-squares solution when they cannot hold (see ``holding_residual``). A copy."""
        return self._holding[0].copy()

    @property
    def holding_residual(self) -> float:
        """‖B Γ_h − r‖ = √(q̈ᵀ A q̈) of the acceleration the holding torques leave at v = 0
        (√kg·m/s²); 0 (to rounding) when the robot can be held. Compare with
        ``unheld_acceleration_norm`` (the same norm at zero torque)."""
        return self._holding[1]

    @cached_property
    def unheld_acceleration_norm(self) -> float:
        """‖r‖ = ‖P_⊥ ĥ‖ = √(q̈ᵀ A q̈) of the acceleration at zero torque and v = 0 (√kg·m/s²)."""
        return float(np.linalg.norm(self._projected[1]))
