"""The task under contacts: its inertia Λ_t and the force the torques produce there (C6, C10).

Part of the contact-consistent terms (:mod:`wbc.dynamics.contact_terms` has the equations): with
Ĵ_⊥ = P_⊥ L⁻¹ Jᵀ = Q_⊥ C (the task directions the contacts leave free, from
:class:`~wbc.dynamics.contact_projection.ContactProjection`), Λ_t⁻¹ = J A_c⁻¹ Jᵀ = Cᵀ C = R_Cᵀ R_C
(the R of a thin QR of Ĵ_⊥), X_c = Λ_t J A_c⁻¹ Sᵀ = R_C⁻¹ U_Cᵀ B, the mass-normalised map
D_c = B̃ᵀ C and the rank decisions: :class:`TaskBlockedError` when the contacts hold a task
direction still (Λ_t does not exist), ``check_rank`` when X_c has rank below the task dimension.
Units: SI (kg for a linear task's Λ_t; N or N·m of force).
"""

from __future__ import annotations

import numpy as np
from scipy.linalg.lapack import dgeqrf, dgesdd

from wbc.dynamics.contact_projection import ContactProjection, upper_triangle
from wbc.dynamics.task_terms import DEFAULT_RCOND, cached_property
from wbc.exceptions import RankDeficientError
from wbc.util import linalg


class TaskBlockedError(RankDeficientError):
    """J A_c⁻¹ Jᵀ is singular: the contacts hold some task direction still (Λ_t does not exist)."""

    def __init__(self, rank: int, required: int, condition_number: float):
        self.rank = rank
        self.required = required
        self.condition_number = condition_number
        Exception.__init__(
            self,
            f"J A_c⁻¹ Jᵀ has rank {rank} < task dimension {required} (condition number "
            f"{condition_number:.3g}): the contacts hold some task direction still (the task "
            "frame is on a held body, or only moves with it), so no torque can accelerate it and "
            "the task inertia under contacts does not exist; choose a task frame that can move "
            "with the contacts held",
        )


class ContactTaskTerms(ContactProjection):
    """The task terms under contacts (the module doc; a base of
    :class:`~wbc.dynamics.contact_terms.ContactTerms`)."""

    @cached_property
    def constrained_task(self) -> np.ndarray:
        """C = Q_⊥ᵀ L⁻¹ Jᵀ, (nv − n_c) × m: Λ_t⁻¹ = Cᵀ C (built on demand)."""
        return self._q_perp.T @ self._projected[0]

    @cached_property
    def inverse_task_inertia(self) -> np.ndarray:
        """Λ_t⁻¹ = J A_c⁻¹ Jᵀ = Cᵀ C, m × m (1/kg for a linear task)."""
        c = self._projected[0]
        out = c.T @ c
        return 0.5 * (out + out.T)

    @cached_property
    def _task_qr(self) -> tuple[np.ndarray, np.ndarray]:
        """(R_C, s): R of the QR of Ĵ_⊥ = Q_⊥ C (the R of C = U_C R_C) and the singular values of C
        relative to the Frobenius norm of Ĵ = L⁻¹ Jᵀ (the same task without contacts): s_i ≪ 1
        means the contacts hold that task direction (nearly) still. Zeros when C has fewer rows
        than m."""
        c = self._projected[0]
        m = c.shape[1]
        if self.robot.nv - self.num_rows < m:
            return np.zeros((m, m)), np.zeros(m)
        qr, _, _, info = dgeqrf(c)
        r = upper_triangle(qr, m)
        j_hat = self.terms._c_full.ravel(order="K")
        top = float(np.sqrt(j_hat @ j_hat))
        s = _singular_values(r) / (top if top > 0 else 1.0)
        return r, s

    def _check_task(self) -> None:
        if self._task_ok:
            return
        s = self._task_qr[1]
        if not s.size or s[-1] < DEFAULT_RCOND:
            m = self.task.dim
            rank = int((s >= DEFAULT_RCOND).sum())
            cond = float(s.max() / s.min()) if s.size == m and s.min() > 0 else float("inf")
            raise TaskBlockedError(min(rank, m - 1), m, cond)

    @cached_property
    def _task_ok(self) -> bool:
        """Λ_t exists: the singular values of ``_task_qr`` (descending) are all ≥ DEFAULT_RCOND."""
        s = self._task_qr[1]
        return bool(s.size) and bool(s[-1] >= DEFAULT_RCOND)

    @cached_property
    def task_inertia(self) -> np.ndarray:
        """Λ_t = (J A_c⁻¹ Jᵀ)⁻¹ = R_C⁻¹ R_C⁻ᵀ, m × m (kg for a linear task) (C6).

        Raises:
            TaskBlockedError: (a RankDeficientError) the contacts hold a task direction still.
        """
        self._check_task()
        r = self._task_qr[0]
        ri = linalg.tri_solve(r, np.eye(r.shape[0]), lower=False)
        lam = ri @ ri.T
        return 0.5 * (lam + lam.T)

    @cached_property
    def _force_factor(self) -> np.ndarray:
        """P = U_Cᵀ B = R_C⁻ᵀ (L_M⁻ᵀ D_c)ᵀ, m × k: ‖X_c Γ − F‖_{Λ_t⁻¹} = ‖P Γ − R_C F‖ and
        X_c = R_C⁻¹ P (C10; Cᵀ B = L_M⁻ᵀ... transposed: Bᵀ C = L_M⁻ᵀ D_c).

        Raises:
            TaskBlockedError: Λ_t does not exist.
        """
        self._check_task()
        lm = self.terms.actuated_inertia_cholesky
        z = linalg.tri_solve(lm, self.actuated_task_map, lower=True, trans=True)  # Bᵀ C, k × m
        return linalg.tri_solve(self._task_qr[0], z.T, lower=False, trans=True)

    @cached_property
    def torque_to_force(self) -> np.ndarray:
        """X_c = Λ_t J A_c⁻¹ Sᵀ = R_C⁻¹ U_Cᵀ B, m × k: the task force of actuated torques (C6).

        Raises:
            TaskBlockedError: Λ_t does not exist.
        """
        return linalg.tri_solve(self._task_qr[0], self._force_factor, lower=False)

    def produced_force(self, tau) -> np.ndarray:
        """F = X_c Γ (C6), N or N·m; when Λ_t does not exist, the least-norm force
        (J A_c⁻¹ Jᵀ)⁺ J A_c⁻¹ Sᵀ Γ that explains the task acceleration of the torques."""
        tau = np.asarray(tau, dtype=float)
        try:
            return self.torque_to_force @ tau
        except TaskBlockedError:
            c = self._projected[0]
            return np.linalg.pinv(self.inverse_task_inertia, hermitian=True) @ (c.T @ self._s_times(tau))

    @cached_property
    def actuated_task_map(self) -> np.ndarray:
        """D_c = B̃ᵀ C = L_Mᵀ Ŝᵀ Ĵ_⊥, k × m: X_c = Λ_t D_cᵀ L_M⁻¹; D without contacts (the
        actuated rows of Ĵ_⊥ with the passive coordinates first)."""
        j_perp = self._projected[0]
        if self._fast:
            return j_perp[self._nb :].copy()
        return self.terms.actuated_inertia_cholesky.T @ (self._s_hat.T @ j_perp)

    @cached_property
    def _gram(self) -> tuple[np.ndarray | None, float]:
        d = self.actuated_task_map
        if d.shape[0] < d.shape[1]:
            return None, 0.0
        try:
            lg = linalg.cholesky_lower(d.T @ d)
        except linalg.NotPositiveDefinite:
            return None, 0.0
        return lg, linalg.triangular_rcond(lg, lower=True)

    @property
    def gram_cholesky(self) -> tuple[np.ndarray | None, float]:
        """(L_G, rcond) of G_c = D_cᵀ D_c (None when the factorisation fails)."""
        return self._gram

    @property
    def singular_values(self) -> np.ndarray:
        """Singular values of D_c (the mass-normalised X_c up to Λ_t), descending."""
        return np.linalg.svd(self.actuated_task_map, compute_uv=False)

    @cached_property
    def normalised_singular_values(self) -> np.ndarray:
        """Singular values of E = D_c R_C⁻¹ (k × m), descending, in [0, 1]: E Eᵀ = D_c Λ_t D_cᵀ,
        so σ_i is the fraction of a task acceleration direction the torques can produce through
        the contacts (all 1 for a fully actuated, contact-free robot). Scale free."""
        self._check_task()
        r_c = self._task_qr[0]
        lg = self._gram[0]
        if lg is not None:  # E has the singular values of L_Gᵀ R_C⁻¹ (m × m): EᵀE = R_C⁻ᵀ G_c R_C⁻¹
            e = linalg.tri_solve(r_c, lg, lower=False, trans=True)
        else:
            e = linalg.tri_solve(r_c, self.actuated_task_map.T, lower=False, trans=True)
        return _singular_values(e)

    def check_rank(self, rcond: float = DEFAULT_RCOND) -> None:
        """Raise RankDeficientError when X_c has rank below the task dimension m.

        X_c = Λ_t D_cᵀ L_M⁻¹ with Λ_t and L_M invertible, so X_c has the rank of D_c. Tests: the
        scale-free singular values of D_c R_C⁻¹ (``normalised_singular_values``) ≥ rcond, and the
        rcond estimate of the Cholesky factor of D_cᵀ D_c (the ideal mapping solves with it) ≥
        rcond, as :meth:`wbc.dynamics.terms.TaskTerms.check_rank`. TaskBlockedError when Λ_t itself does not
        exist.
        """
        s = self.normalised_singular_values
        lg, rc = self._gram
        m = self.task.dim
        if lg is None or rc < rcond or s.size < m or s[-1] < rcond:
            rank = int((s >= rcond).sum())
            cond = float(s.max() / s.min()) if s.size == m and s.min() > 0 else float("inf")
            raise RankDeficientError(min(rank, m - 1), m, cond, what="X_c = Λ_t J A_c⁻¹ Sᵀ")


def _singular_values(a: np.ndarray) -> np.ndarray:
    """Singular values of a small matrix, descending (LAPACK dgesdd without vectors)."""
    if not a.size:
        return np.zeros(0)
    _, s, _, info = dgesdd(a, compute_uv=0)
    if info != 0:  # pragma: no cover - does not converge only for non-finite input
        return np.linalg.svd(a, compute_uv=False)
    return s
