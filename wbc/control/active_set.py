"""The warm-started active-set method of the ``qp`` controller: the exact lexicographic optimum.

Limits tend to stay active from one 1 ms control step to the next, so the previous step's active
set is a good first working set: primal–dual rounds on the working set, then a primal active-set
phase if they do not settle, every answer verified by the KKT conditions. For a working set that
leaves the force reachable the optimum is the ideal torques plus the least acceleration-energy
correction that keeps the force (one Cholesky factorisation of a small matrix); otherwise a
least-squares solve of the primary on the free torques. See :class:`ActiveSet`.

:func:`first_solve` is the compiled counterpart (:func:`wbc._fused.lexicographic_box`): the same
exact solve and KKT test on the first working set, else on the working set of the ε-QP found by a
compiled box-QP active-set method — for a new state the previous step's active set is no guess,
and the primal phase's rounds in NumPy cost tens of µs each. Where its test does not verify the
answer, :meth:`ActiveSet.run` finishes from that working set.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import LinAlgError
from scipy.linalg.lapack import dgeqrf, dgesdd, dorgqr, dposv, dpotrf, dpotrs

from wbc._native import _fused
from wbc.control.qp_common import ABSURD_RATIO, limit_thresholds
from wbc.control.qp_problem import tri_solve
from wbc.util.linalg import trtrs as dtrtrs  # BLAS-backed: one thread for small solves

# ---------------------------------------------------------------------- warm-started active set
_PIVOT_RATIO = 1e-8
"""Smallest squared Cholesky pivot of N_aa relative to the held torque's M_ii of a working set
treated as force-reachable. A pivot² is the part of the torque's acceleration energy left free by
the force and the torques held before it; the force error of the reachable solve grows as 1e-16
over the smallest ratio. Below it the unreachable solve (an SVD) is used, which is exact either
way."""

_GRAM_RCOND = 1e-2
"""rcond(L_G) above which the force directions E = D L_G⁻ᵀ come from the Gram factor (else a QR)."""

PDAS_ROUNDS = 3
"""Primal–dual rounds before the (monotone) primal active-set phase takes over."""

BOX_QP_ROUNDS = 8
"""Primal–dual rounds of the compiled ε-QP solve (:func:`first_solve`) before its primal
phase takes over."""


class TorqueLimits:
    """Tolerances of the active-set method and of ``active_limits`` for one pair of limits."""

    __slots__ = (
        "lower",
        "upper",
        "key",
        "finite",
        "xtol",
        "lbt",
        "ubt",
        "lo_at",
        "hi_at",
        "absurd",
        "absurd2",
        "fused",
    )

    def __init__(self, lower: np.ndarray, upper: np.ndarray):
        self.lower, self.upper = lower, upper
        self.key = lower.tobytes() + upper.tobytes()
        fin_l, fin_u = np.isfinite(lower), np.isfinite(upper)
        self.finite = bool(fin_l.all() and fin_u.all())
        mags = np.concatenate([-lower[fin_l], upper[fin_u]])
        span = float(mags.max()) if mags.size else 1.0
        # a free torque beyond a limit by less than xtol is on it (1e-10 of the largest limit)
        self.xtol = xtol = 1e-10 * (span if span > 0.0 else 1.0)
        self.lbt, self.ubt = lower - xtol, upper + xtol
        # at a limit: within 1e-9 relative (``Solution.active_limits``)
        self.lo_at, self.hi_at = limit_thresholds(lower, upper)
        # a Γ₀ beyond this is absurd (ABSURD_RATIO times the largest finite limit, at least 1)
        self.absurd = ABSURD_RATIO * max(float(mags.max()) if mags.size else 0.0, 1.0)
        self.absurd2 = self.absurd * self.absurd
        # the thresholds for the compiled fast path (wbc._fused), None on the pure-Python path
        self.fused = None if _fused is None else _fused.Limits(lower, upper, self.lo_at, self.hi_at)

    def at_limits(self, tau: np.ndarray) -> np.ndarray:
        """Indices where tau is at its lower or upper limit (to 1e-9 relative)."""
        return ((tau <= self.lo_at) | (tau >= self.hi_at)).nonzero()[0]


class ActiveSet:
    """The lexicographic optimum by an active-set method in the original torques (module doc).

    For a working set (``side``: +1 held at the upper limit, −1 at the lower one, 0 free), two
    cases:

    * the force stays exactly reachable (the free torques' P_f has full row rank). With
      N = L_M (I − E Eᵀ) L_Mᵀ = M − U Uᵀ (M = Φ⁻¹ = L_M L_Mᵀ, E an orthonormal basis of the range
      of D — D L_G⁻ᵀ when the Gram factor is well conditioned, else from a QR of D —, U = L_M E:
      the inertia of the force null space, rank k − m) the optimum is the ideal torques plus the
      Φ-least correction that keeps the force:

          Γ = Γ* + N[:, a] w,   N_aa w = x_a − Γ*_a,

      and w is the multiplier of the held torques (Φ(Γ − Γ₀) = Y_a μ + E_a w: wrong sign w > 0
      at an upper limit, w < 0 at a lower one). One Cholesky of the small N_aa; N_aa singular
      ⇔ P_f rank deficient ⇔ the force is unreachable with this working set;
    * the force is unreachable: the free torques minimise the primary ‖P_f x_f − b‖ (SVD of the
      column-normalised m × n_f matrix, n_f ≤ m in practice), then the secondary in its null
      space if any; multipliers as in :func:`polish_lexicographic` (primary where it is not zero, else
      the secondary one).

    :meth:`run`: a few primal–dual rounds (jump to the working set's optimum, hold every free
    torque beyond a limit, release every held one of wrong-sign multiplier) — from the previous
    step's active set they usually end in the first round — then, if they have not converged,
    a primal active-set phase that cannot cycle (barring exact ties): from the last round's
    optimum clipped into the limits, move towards the working set's optimum up to the first
    limit met, which is then held; at the optimum release the held torque of the worst
    multiplier. The answer is returned only when the KKT conditions hold.
    """

    __slots__ = (
        "pb",
        "ideal",
        "lb",
        "ub",
        "lbt",
        "ubt",
        "xtol",
        "tau0",
        "lm",
        "N",
        "nullity",
        "tol_piv",
        "exact",
        "force",
        "_P",
        "_p",
        "_icn",
        "_tol1",
        "_phi",
        "capped",
    )

    def __init__(self, pb, force, tau0, ideal, lim: TorqueLimits, exact: bool):
        t = pb.t
        lm = t.actuated_inertia_cholesky
        d = t.actuated_task_map
        m = d.shape[1]
        if pb.rc >= _GRAM_RCOND:
            # E = D L_G⁻ᵀ is orthonormal to 1e-16 / rcond(L_G)² ≤ 1e-12: U = L_M E from the
            # Gram factor the ideal torques used
            ut, info = dtrtrs(pb.gram_factor, t._jhat_t.T, lower=1)  # L_G⁻¹ (L_M D)ᵀ
            if info != 0:
                raise LinAlgError(f"singular Gram factor (LAPACK dtrtrs info={info})")
            u = ut.T
        else:
            # E by a QR of D: orthonormal to rounding however D is conditioned
            qr, tau, _, info = dgeqrf(d)
            if info != 0:
                raise LinAlgError(f"LAPACK dgeqrf failed (info={info})")
            e, _, info = dorgqr(qr, tau)
            if info != 0:
                raise LinAlgError(f"LAPACK dorgqr failed (info={info})")
            # and the ideal torques again from it (D (DᵀD)⁻¹ = E R_D⁻ᵀ: exact to cond(D) · 1e-16,
            # the Gram solve only to cond(D)² · 1e-16); the working-set optima inherit their force
            y, info = dtrtrs(qr[:m], t.inverse_task_inertia @ force, lower=0, trans=1)
            if info != 0:
                raise LinAlgError(f"singular R of D (LAPACK dtrtrs info={info})")
            u = lm @ e
            ideal = u @ y
            if tau0 is not None:
                r0 = tri_solve(lm, tau0, lower=1)
                r0 -= e @ (e.T @ r0)
                ideal += lm @ r0
        mm = t.actuated_inertia  # M = L_M L_Mᵀ (shared with the terms)
        self.tol_piv = _PIVOT_RATIO * mm.diagonal()  # on the pivots², against diag(M)
        mm = mm - u @ u.T
        self.N, self.nullity = mm, ideal.size - m  # N = M − U Uᵀ, of rank k − m
        self.pb, self.ideal, self.tau0, self.lm, self.exact, self.force = (pb, ideal, tau0, lm, exact, force)
        self.lb, self.ub, self.lbt, self.ubt, self.xtol = (lim.lower, lim.upper, lim.lbt, lim.ubt, lim.xtol)
        self._P = self._phi = None
        self.capped = False  # :meth:`run` gave up: out of steps, or a working set it cannot solve

    # ---------------------------------------------------------------- the method
    def run(self, side, max_steps: int):
        """(Γ, side, rounds) at the verified optimum from the working set ``side``, or None when
        the primal phase has not converged in ``max_steps`` steps or a working set's solve failed
        (then :attr:`capped` is set: the method gave up on this problem)."""
        lb, ub, lbt, ubt = self.lb, self.ub, self.lbt, self.ubt
        rounds = 0
        for _ in range(PDAS_ROUNDS):
            rounds += 1
            out = self.solve(side)
            if out is None:
                self.capped = True
                return None
            x, a, wrong, _ = out
            up = (x > ubt).nonzero()[0]
            down = (x < lbt).nonzero()[0]
            if not (up.size or down.size or wrong is not None):
                return self._done(x, side, rounds)
            side[up] = 1
            side[down] = -1
            if wrong is not None:
                side[a[wrong]] = 0
        # primal phase, from the last working set's optimum clipped into the limits (feasible)
        side[:] = 0
        side[x >= ub] = 1
        side[x <= lb] = -1
        x = np.minimum(np.maximum(x, lb), ub)
        xtol = self.xtol
        inf = np.full(x.size, np.inf)
        for _ in range(max_steps):
            rounds += 1
            out = self.solve(side)
            if out is None:
                self.capped = True
                return None
            xt, a, wrong, rank = out
            # ratio test over all torques (held ones do not move: xt = x = their limit)
            step = xt - x
            gap = np.where(step > 0.0, ub, lb)
            gap -= x
            room = np.divide(gap, step, out=inf.copy(), where=abs(step) > xtol)
            j = int(room.argmin())
            if room[j] < 1.0:  # blocked by a limit: move to it and hold that torque there
                step *= max(float(room[j]), 0.0)
                x += step
                if step[j] > 0:
                    side[j], x[j] = 1, ub[j]
                else:
                    side[j], x[j] = -1, lb[j]
                continue
            x = xt
            if wrong is None:
                return self._done(x, side, rounds)
            side[a[int(rank.argmax())]] = 0  # release the worst
        self.capped = True
        return None

    def _done(self, x, side, rounds):
        if not np.isfinite(x).all():
            return None
        return np.minimum(np.maximum(x, self.lb), self.ub), side, rounds

    def solve(self, side):
        """The working set's optimum: (x, held, wrong, rank) or None.

        ``wrong``: held torques (a mask over ``held``) whose multiplier has the wrong sign, None
        if there is none; ``rank``: how wrong (the primal phase releases the largest first).
        """
        a = side.nonzero()[0]
        if not a.size:
            return self.ideal.copy(), a, None, None
        sa = side.take(a)
        xa = np.where(sa > 0, self.ub.take(a), self.lb.take(a))
        if a.size <= self.nullity:  # else N_aa is singular by dimension
            nfa = self.N.take(a, 1)
            naa = nfa.take(a, 0)
            c, info = dpotrf(naa, lower=1, clean=0)
            if info == 0:
                piv = c.diagonal()
                if (piv * piv >= self.tol_piv.take(a)).all():
                    w, info = dpotrs(c, xa - self.ideal.take(a), lower=1)
                    if info == 0:
                        x = nfa @ w
                        x += self.ideal
                        x[a] = xa
                        sw = sa * w
                        top = float(sw.max())
                        if top > 0.0:
                            wrong = sw > 1e-9 * max(top, -float(sw.min()))
                            if wrong.any():
                                return x, a, wrong, sw
                        return x, a, None, sw
        if self.exact:
            return None  # the hard force equality cannot hold on this working set
        return self._unreachable(side, a, sa, xa)

    # ---------------------------------------------------------------- unreachable force
    def _primary(self):
        pb = self.pb
        P = pb.P
        self._P, self._p = P, pb.p(self.force)
        cn = np.sqrt(np.einsum("ij,ij->j", P, P))
        self._icn = 1.0 / np.where(cn > 0.0, cn, 1.0)
        self._tol1 = 1e-9 * max(float(abs(self._p).max()), 1e-300)

    def _gradient(self, x):
        """∇f₂ = Φ (Γ − Γ₀): the secondary in the Φ metric (on the primary's level set it equals
        the H₂ form up to a term in the range of Pᵀ, which the multiplier ν absorbs)."""
        r = x if self.tau0 is None else x - self.tau0
        g, info = dpotrs(self.lm, r, lower=1)
        if info != 0:  # pragma: no cover - invalid arguments only
            raise LinAlgError(f"LAPACK dpotrs failed (info={info})")
        return g

    def _unreachable(self, side, a, sa, xa):
        if self._P is None:
            self._primary()
        if self.pb.damped:  # Λ⁻¹ numerically singular: leave it to the backend
            return None
        P, p = self._P, self._p
        f = (side == 0).nonzero()[0]
        nf = f.size
        x = np.empty(self.ideal.size)
        x[a] = xa
        Pa = P.take(a, 1)
        r = 0
        if nf:
            b = p - Pa @ xa
            sf = self._icn.take(f)
            Pf = P.take(f, 1)
            Pf *= sf
            u, s, vt, info = dgesdd(Pf, compute_uv=1, full_matrices=1)
            if info != 0:
                return None
            r = int(np.count_nonzero(s > 1e-12 * s[0])) if s[0] > 0 else 0
            ur, vr, sr = u[:, :r], vt[:r], s[:r]
            xf = (ur.T @ b) / sr @ vr
            xf *= sf
            if r < nf:  # the secondary in the null space of P_f
                if self._phi is None:
                    self._phi = self.pb.t.actuated_inverse_inertia
                x[f] = xf
                zs = vt[r:].T * sf[:, None]
                g = self._gradient(x).take(f)
                hz = zs.T @ self._phi.take(f, 0).take(f, 1) @ zs
                _, y, info = dposv(hz, zs.T @ g, lower=0)
                if info != 0:
                    return None
                xf -= zs @ y
            x[f] = xf
        res = P @ x
        res -= p
        s1 = Pa.T @ res
        s1 *= self._icn.take(a)
        s1 *= sa  # primary multipliers (column-normalised), > 0: wrong sign
        tol1 = self._tol1
        wrong = s1 > tol1
        if wrong.any():
            return x, a, wrong, np.where(wrong, s1, -np.inf)
        weak = s1 >= -tol1
        if not weak.any():
            return x, a, None, s1
        g = self._gradient(x)
        g2 = g.take(a)
        if r:
            g2 -= Pa.T @ (ur @ ((vr @ (sf * g.take(f))) / sr))
        g2 *= sa
        wrong = weak & (g2 > 1e-8 * max(float(abs(g).max()), 1e-300))
        if wrong.any():
            return x, a, wrong, np.where(wrong, g2, -np.inf)
        return x, a, None, g2


# ---------------------------------------------------------------------- the first solve of a state
WARM_NEAR = 0.2
"""The previous step's active set starts :func:`first_solve` when the ideal torques moved by at
most this fraction of their largest magnitude since that step (a control loop's next state);
otherwise the state is a new one, for which it is no guess, and the limits the ideal torques
exceed start it."""

EPS_QP_WEIGHT = 1e-8
"""ε of the ε-QP whose working set starts the exact method at a new state, relative to the
primary's scale: ε = weight · trace(Pᵀ P) / trace(Φ) (:func:`wbc._fused.lexicographic_box`)."""


def first_solve(
    pb, force, tau0, ideal, lim: TorqueLimits, previous=None, previous_ideal=None
) -> tuple[np.ndarray | None, np.ndarray | None, int]:
    """(Γ, working set, linear solves) of the compiled solve of the lexicographic problem
    (:func:`wbc._fused.lexicographic_box`): Γ the verified optimum; or None with the working set
    of the ε-QP for :meth:`ActiveSet.run` (the exact solve on it was not verified there: a rank
    decision, or a limit to add or release); or (None, None, ·) when there is no compiled core,
    X is rank deficient or Λ⁻¹ numerically singular, or the ε-QP did not converge.

    The first working set is ``previous`` (the previous step's active set, not modified) when the
    ideal torques moved by at most :data:`WARM_NEAR` of their largest magnitude since
    ``previous_ideal`` (a control loop's next state), else the limits the ideal torques exceed; the
    exact optimum on it is tried first, then on the working set of the ε-QP (primary Pᵀ P =
    Y_a Λ Y_aᵀ plus ε times the acceleration-energy metric Φ), which is the lexicographic
    problem's for a small ε, barring multipliers within O(ε) of zero. Both run in the compiled
    core, where each round of :class:`ActiveSet` costs tens of µs in NumPy calls. The limits are
    those of ``lim``.
    """
    if _fused is None or pb.damped:
        return None, None, 0
    t = pb.t
    lc = t._lambda_inv_factor
    lg = pb.gram_factor
    if lc is None or lg is None:
        return None, None, 0
    side = np.empty(ideal.size, dtype=np.int8)
    tau, solves, status = _fused.lexicographic_box(
        np.asfortranarray(t._ya),
        lc,
        t.actuated_inertia_cholesky,
        np.asfortranarray(t._jhat_t),
        lg,
        ideal,
        force,
        tau0,
        lim.lower,
        lim.upper,
        lim.lbt,
        lim.ubt,
        side,
        previous,
        previous_ideal,
        WARM_NEAR,
        EPS_QP_WEIGHT,
        pb.rc >= _GRAM_RCOND,
        BOX_QP_ROUNDS,
        3 * side.size + 10,
    )
    if status == 2:
        return None, None, solves
    return tau, side, solves
