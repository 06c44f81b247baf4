"""The reduced problem of the ``qp`` controller at one state: the QP in the actuated torques alone.

q̈ is eliminated exactly (the derivation is in :mod:`wbc.control.qp`), which leaves a problem in
Γ_a with box constraints only. :class:`ReducedProblem` holds its matrices, built lazily from the
per-state :class:`~wbc.dynamics.terms.TaskTerms` so that a step that needs only the ideal torques
pays only for them: the primary ½ ‖P Γ − p‖² (the force error in the Λ⁻¹ metric), the secondary
½ (Γ − Γ₀)ᵀ H₂ (Γ − Γ₀) (the acceleration energy in the force null space), the ε-weighted sum
the backend solves, and the equality X Γ = F_d of ``exact_force``. :class:`LexicographicProblem`
is what a :class:`~wbc.control.solution.Solution` keeps of it to check its torques against the
lexicographic problem (:func:`wbc.control.optimality.lexicographic_kkt`).
"""

from __future__ import annotations

from dataclasses import dataclass
from math import isfinite

import numpy as np
from scipy.linalg import LinAlgError
from scipy.linalg.lapack import dpotrf, dpotrs

from wbc.control.mappings import ideal_from_gram
from wbc.control.optimality import OptimalityCheck, lexicographic_kkt, not_checkable
from wbc.dynamics.terms import TaskTerms
from wbc.util.linalg import trtrs as dtrtrs  # BLAS-backed: one thread for small solves


# ---------------------------------------------------------------------- the reduced problem
class ReducedProblem:
    """The QP data of one state, from the terms (the algebra of the module docstring).

    With Y_a = (A⁻¹ Jᵀ)_a (k × m, the actuated rows), X = Λ Y_aᵀ (Eq. 23) and the primary cost is
    ½ ‖P Γ − p‖² with P = L_c⁻¹ Y_aᵀ, p = L_cᵀ F (Λ⁻¹ = L_c L_cᵀ), so that ‖P Γ − p‖ =
    ‖X Γ − F‖_{Λ⁻¹}; the primary Hessian is Pᵀ P = Xᵀ Λ⁻¹ X. The secondary Hessian is
    H₂ = Φ − W_E W_Eᵀ, the Φ-metric projector onto the force null space, with W_E = Rᵀ E and E an
    orthonormal basis of the range of D (E = D L_G⁻ᵀ from the Gram factor L_G of Dᵀ D; from an SVD
    of D when X is rank deficient). Only what the ideal torques need is computed at once; the QP
    matrices are built on first use, so that a step whose ideal torques are within the limits does
    not pay for them.
    """

    __slots__ = (
        "t",
        "rank",
        "damped",
        "rc",
        "overflow",
        "_weight",
        "_lg",
        "_Lc",
        "_pinv",
        "_P",
        "_WE",
        "_phi",
        "_eps",
        "_Ya",
        "_H2",
        "_g2",
        "_tau0",
    )

    def __init__(self, t: TaskTerms, secondary_weight: float, rcond: float):
        self.t = t
        m = t.jacobian.shape[0]
        lg, rc = t._gram
        self.rc = rc
        if lg is not None and rc >= rcond:
            self.rank, self.damped, self._lg = m, False, lg
        else:  # rank deficient (or too ill-conditioned for the Gram solve)
            s = t.singular_values
            self.rank = int(np.count_nonzero(s > rcond * s[0])) if s.size and s[0] > 0 else 0
            self.damped, self._lg = True, None
        self._weight = secondary_weight
        self.overflow = None  # (ideal torques at unit scale, scale) when they overflow float64
        self._Lc = self._pinv = self._P = self._WE = self._Ya = self._H2 = self._g2 = None
        self._tau0 = None

    @property
    def gram_factor(self) -> np.ndarray | None:
        """L_G, the lower Cholesky factor of G = Dᵀ D (m × m), or None when X is rank deficient."""
        return self._lg

    # ---------------------------------------------------------------- the ideal torques
    def ideal(self, force, tau0, damping: float) -> np.ndarray:
        """The ideal torques (Eq. 24–25), damped when X is rank deficient (as ``ideal_torques``).

        Γ = Γ₀ + Ĵᵀ G⁻¹ (Λ⁻¹ F − Y_aᵀ Γ₀), G = Dᵀ D (:mod:`wbc.control.mappings`); damped:
        Γ = L_M [ D (G + μ²I)⁻¹ Λ⁻¹ F + (I − D G⁺ Dᵀ) L_M⁻¹ Γ₀ ].
        """
        t = self.t
        if not self.damped:
            tau = ideal_from_gram(t, self._lg, force, tau0)
            if isfinite(tau.dot(tau)) or np.isfinite(tau).all():
                return tau
        else:
            d = t.actuated_task_map
            lm = t.actuated_inertia_cholesky
            xdd = t.inverse_task_inertia @ force  # the task acceleration Λ⁻¹ F
            g = d.T @ d
            lam2 = damping * damping * max(float(np.trace(g)), 1e-300)
            y = d @ np.linalg.solve(g + lam2 * np.eye(g.shape[0]), xdd)
            if tau0 is not None:
                r_tau0 = tri_solve(lm, tau0, lower=1)
                y += r_tau0 - d @ np.linalg.lstsq(g, d.T @ r_tau0, rcond=None)[0]
            tau = lm @ y
            if np.isfinite(tau).all():
                return tau
        # finite inputs, but an intermediate overflowed: the mapping is linear in (F, Γ₀), so
        # keep the torques at unit scale (``overflow``: the step is answered by a fallback)
        scale = max(
            float(abs(force).max(initial=0.0)), 0.0 if tau0 is None else float(abs(tau0).max(initial=0.0))
        )
        if self.overflow is None and 0.0 < scale < np.inf and np.isfinite(force).all():
            unit = self.ideal(force / scale, None if tau0 is None else tau0 / scale, damping)
            if np.isfinite(unit).all():
                self.overflow = (unit, scale)
        return np.zeros_like(tau)

    # ---------------------------------------------------------------- primary: P, p
    @property
    def Ya(self) -> np.ndarray:
        """Y_a = (A⁻¹ Jᵀ)_a, k × m: Y_aᵀ Γ = Dᵀ R Γ is the task acceleration of Γ."""
        if self._Ya is None:
            self._Ya = self.t._ya
        return self._Ya

    def _metric(self) -> None:
        """L_c (Λ⁻¹ = L_c L_cᵀ), or a pseudo-inverse square root when J A⁻¹ Jᵀ is singular."""
        lam_inv = self.t.inverse_task_inertia
        c = self.t._lambda_inv_factor  # rcond ≥ 1e-7 implies the diagonal test below
        if c is not None:
            self._Lc, self._pinv = c, None
            return
        c, info = dpotrf(lam_inv, lower=1, clean=1)
        if info == 0 and np.isfinite(c).all() and c.diagonal().min() > 1e-8 * c.diagonal().max():
            self._Lc, self._pinv = c, None
            return
        # J rank deficient: Λ is infinite along some task directions; use the pseudo-inverse
        w, V = np.linalg.eigh(lam_inv)
        keep = w > 1e-12 * max(float(w.max()), 1e-300)
        self._Lc = None
        self._pinv = V[:, keep] / np.sqrt(w[keep])  # K with Λ⁺ = K Kᵀ
        self.damped = True

    @property
    def P(self) -> np.ndarray:
        """P (m × k) with ½ ‖P Γ − p‖² the primary cost; Pᵀ P = Xᵀ Λ⁻¹ X."""
        if self._P is None:
            if self._Lc is None and self._pinv is None:
                self._metric()
            if self._Lc is not None:
                self._P = tri_solve(self._Lc, self.Ya.T, lower=1)
            else:
                self._P = self._pinv.T @ self.Ya.T
        return self._P

    def p(self, force) -> np.ndarray:
        """p = L_cᵀ F, so that ‖P Γ − p‖ = ‖X Γ − F‖_{Λ⁻¹}."""
        self.P  # noqa: B018  (sets the metric)
        if self._Lc is not None:
            return self._Lc.T @ force
        return self._pinv.T @ (self.t.inverse_task_inertia @ force)

    def force(self, tau) -> np.ndarray:
        """F = X Γ = Λ Y_aᵀ Γ (Eq. 23), by a solve with Λ⁻¹ (pseudo-inverse when singular)."""
        self.P  # noqa: B018
        xdd = self.Ya.T @ tau
        if self._Lc is not None:
            return cho_solve(self._Lc, xdd)
        return self._pinv @ (self._pinv.T @ xdd)

    # ---------------------------------------------------------------- secondary: H₂
    def _setup_secondary(self) -> None:
        t = self.t
        if not self.damped:
            we_t = tri_solve(self._lg, self.Ya.T, lower=1)  # W_Eᵀ = L_G⁻¹ Y_aᵀ (m × k)
        else:
            u, s, _ = np.linalg.svd(t.actuated_task_map, full_matrices=False)
            r = self.rank
            we_t = tri_solve(t.actuated_inertia_cholesky, u[:, :r], lower=1, trans=1).T
        self._WE = we_t
        self._phi = t.actuated_inverse_inertia
        # scale of the primary in the mass-normalised coordinates y = R Γ: trace(D Λ Dᵀ) =
        # trace(Λ G) (its eigenvalues are in (0, 1], all 1 on a fully actuated robot)
        self.P  # noqa: B018  (sets the metric)
        if self._Lc is not None:
            root = self._lg if self._lg is not None else t.actuated_task_map.T
            half = tri_solve(self._Lc, root, lower=1)
        else:
            half = self._pinv.T @ t.actuated_task_map.T
        trace = float(np.einsum("ij,ij->", half, half))
        self._eps = self._weight * (trace if trace > 0 else 1.0)

    @property
    def phi(self) -> np.ndarray:
        if self._WE is None:
            self._setup_secondary()
        return self._phi

    @property
    def eps(self) -> float:
        """ε_abs = secondary_weight · trace(D Λ Dᵀ) (the primary's scale, mass-normalised)."""
        if self._WE is None:
            self._setup_secondary()
        return self._eps

    def secondary(self, tau0):
        """H₂ = Φ − W_E W_Eᵀ and g₂ = −H₂ Γ₀ of the secondary term alone (½ Γᵀ H₂ Γ + g₂ᵀ Γ).

        Computed once per state and Γ₀ (the arrays are shared: do not modify them).
        """
        if self._H2 is None or self._tau0 is not tau0:
            if self._WE is None:
                self._setup_secondary()
            we_t = self._WE
            H2 = self._phi - we_t.T @ we_t
            self._H2 = H2
            self._g2 = -(H2 @ tau0) if tau0 is not None else np.zeros(H2.shape[0])
            self._tau0 = tau0
        return self._H2, self._g2

    # ---------------------------------------------------------------- the ε-QP
    def hessian_gradient(self, force, tau0):
        """H = Pᵀ P + ε H₂ and g = −Pᵀ p + ε g₂ of ½ Γᵀ H Γ + gᵀ Γ (module docstring).

        With L_c and L_G (X of full rank), from m × m blocks: Pᵀ P = Y_a Λ Y_aᵀ, W_E W_Eᵀ =
        Y_a G⁻¹ Y_aᵀ and Pᵀ p = Y_a F, so H = ε Φ + Y_a (Λ − ε G⁻¹) Y_aᵀ and
        g = −Y_a (F − ε G⁻¹ Y_aᵀ Γ₀) − ε Φ Γ₀; ε = weight · trace(Λ G).
        """
        if self._Lc is None and self._pinv is None:
            self._metric()
        if self._Lc is not None and self._lg is not None:
            t = self.t
            eye = _EYE.get(self.rank)
            if eye is None:
                eye = _EYE[self.rank] = np.eye(self.rank)
            lam, _ = dpotrs(self._Lc, eye, lower=1)
            ginv, _ = dpotrs(self._lg, eye, lower=1)
            if self._WE is None:
                trace = float(np.einsum("ij,ji->", lam, t._dtd))
                self._eps = self._weight * (trace if trace > 0 else 1.0)
            eps = self._eps
            ya = self.Ya
            lam -= eps * ginv
            H = ya @ (lam @ ya.T)
            phi = t.actuated_inverse_inertia
            H += eps * phi
            H += H.T
            H *= 0.5
            if tau0 is None:
                g = ya @ force
            else:
                g = ya @ (force - eps * (ginv @ (ya.T @ tau0)))
                g += eps * (phi @ tau0)
            g *= -1.0
            return H, g
        P = self.P
        H2, g2 = self.secondary(tau0)
        eps = self._eps
        H = P.T @ P
        H += eps * H2
        H += H.T
        H *= 0.5
        g = P.T @ self.p(force)
        g *= -1.0
        if tau0 is not None:
            g += eps * g2
        return H, g

    def equality(self, force):
        """X Γ = F_d as P Γ = p (m rows, in the Λ⁻¹ metric)."""
        return self.P, self.p(force)


_EYE: dict[int, np.ndarray] = {}


class LexicographicProblem:
    """The lexicographic problem of one step (:mod:`wbc.control.qp`), for the KKT check of its result.

    First ½ ‖P Γ − p‖² (the force error ‖X Γ − F_d‖²_{Λ⁻¹}) over the box [``lower``, ``upper``] —
    with ``exact`` the equality P Γ = p instead —, then the null-space term
    ½ (Γ − Γ₀)ᵀ H₂ (Γ − Γ₀) among its minimisers. The matrices come from the step's
    :class:`ReducedProblem`, computed only when :meth:`check` is called.
    """

    __slots__ = ("pb", "force", "tau0", "lower", "upper", "exact")

    def __init__(self, pb: ReducedProblem, force, tau0, lower, upper, exact: bool):
        self.pb, self.force, self.tau0 = pb, force, tau0
        self.lower, self.upper, self.exact = lower, upper, exact

    def check(self, tau, tol: float, *, force_residual: float = float("nan")) -> OptimalityCheck:
        """The KKT conditions of both levels at Γ (:func:`wbc.control.optimality.lexicographic_kkt`)."""
        pb = self.pb
        try:
            P, p = pb.P, pb.p(self.force)
            H2, g2 = pb.secondary(self.tau0)
        except (LinAlgError, ValueError, ArithmeticError) as exc:
            return not_checkable(
                f"the problem's matrices could not be formed: {exc}", tol, force_residual=force_residual
            )
        return lexicographic_kkt(
            P, p, H2, g2, self.lower, self.upper, tau, tol, exact=self.exact, force_residual=force_residual
        )


def cho_solve(c, b):
    """A⁻¹ b from the lower Cholesky factor ``c`` of A (LAPACK dpotrs; LinAlgError on failure)."""
    x, info = dpotrs(c, b, lower=1)
    if info != 0:  # pragma: no cover - invalid arguments only
        raise LinAlgError(f"LAPACK dpotrs failed (info={info})")
    return x


def tri_solve(t, b, *, lower: int, trans: int = 0):
    """T⁻¹ b (T⁻ᵀ b with ``trans=1``) for a triangular T (LAPACK dtrtrs; LinAlgError when singular)."""
    x, info = dtrtrs(t, b, lower=lower, trans=trans)
    if info != 0:
        raise LinAlgError(f"singular triangular matrix (LAPACK dtrtrs info={info})")
    return x


@dataclass(slots=True)
class ScaledQP:
    """The ε-QP as the backend sees it: Jacobi-scaled, Γ = c · d ∘ z = ``sd`` ∘ z.

    d_i = H_ii^{-1/2} gives a unit-diagonal Hessian and c, the magnitude of the warm start, O(1)
    variables, so every backend's tolerances are relative to the problem.

    Attributes:
        d: the Jacobi scaling (k).
        c: the variable scale (> 0).
        sd: c · d, the scaled variable's unit per torque (k; N or N·m).
        H, g: Hessian and gradient of ½ zᵀ H z + gᵀ z.
        Aeq, beq: the force equality (``exact_force``) in z, or None.
        lb, ub: the torque limits in z (±inf kept).
        z0: the warm start: the ideal torques clipped into the limits, in z.
    """

    d: np.ndarray
    c: float
    sd: np.ndarray
    H: np.ndarray
    g: np.ndarray
    Aeq: np.ndarray | None
    beq: np.ndarray | None
    lb: np.ndarray
    ub: np.ndarray
    z0: np.ndarray


def scaled_qp(pb: ReducedProblem, force, tau0, ideal, lower, upper, exact_force: bool) -> ScaledQP:
    """The backend's problem at this step: H, g of :meth:`ReducedProblem.hessian_gradient`, scaled
    (:class:`ScaledQP`), with the limits [``lower``, ``upper``] and the force equality when
    ``exact_force``."""
    H, g = pb.hessian_gradient(force, tau0)
    d = 1.0 / np.sqrt(H.diagonal())
    x0 = np.minimum(np.maximum(ideal, lower), upper)
    c = float(abs(x0 / d).max()) if x0.size else 1.0
    if not (0.0 < c < np.inf):
        c = 1.0
    sd = c * d
    Hs = H * d
    Hs *= d[:, None]
    gs = g * (d / c)
    if exact_force:
        Aeq, beq = pb.equality(force)
        Aeq = Aeq * sd
    else:
        Aeq = beq = None
    return ScaledQP(d, c, sd, Hs, gs, Aeq, beq, lower / sd, upper / sd, x0 / sd)
