"""Polishing a QP backend's answer into an exact optimum, from its active set.

:func:`polish_lexicographic` solves the lexicographic problem (primary force error exactly, then
the secondary term among the primary's minimisers: the limit ε → 0 of the ε-QP) by an active-set
method on the Jacobi-scaled problem, started at the backend's answer and multipliers;
:func:`polish_weighted` finds the exact optimum of the ε-QP itself (equality-constrained KKT
solves, :func:`kkt_solve`). Both accept a result only when its KKT conditions hold, else return
None (the caller keeps the backend's answer).
"""

from __future__ import annotations

import numpy as np
from scipy.linalg.lapack import dgesv, dposv


# ---------------------------------------------------------------------- polish (exact KKT)
def polish_lexicographic(
    P, p, H2, g2, lb, ub, x, zdual, ideal_z, *, exact=False, max_steps=None, pd_rounds: int = 8
):
    """Exact lexicographic optimum, by an active-set method started at the backend's answer.

    Problem (scaled): first minimise f₁ = ½ ‖P x − p‖² over the box, then, among its
    minimisers (they share the force), minimise f₂ = ½ xᵀ H₂ x + g₂ᵀ x: the limit ε → 0 of the
    ε-QP. The working set (torques held at a limit) starts as the limits the backend's answer
    is at (or whose box multiplier is nonzero). For a working set the free torques are
    x_f = P_f⁺ b + Z y (b the primary target left to them, Z a basis of the null space of P_f,
    y minimising f₂; see :func:`_lex_working_set`), and the multiplier of a held torque is the
    primary gradient P_aᵀ (P x − p) where it is not zero, else the secondary one ∇f₂ + P_aᵀ ν (ν
    the multiplier of the free rows, unique in the range of P_f).

    Phase 1, primal–dual active set (a few rounds): jump to the working set's optimum, hold every
    free torque beyond a limit, release every held torque of wrong-sign multiplier. It converges
    in one or two rounds from a good guess, but can cycle. Phase 2, if needed, a primal
    active-set method from the backend's answer: move towards the working set's optimum,
    stopping at the first limit met (held from then on); at the optimum release the held torque
    of the most wrong-sign multiplier (primary ones first). Each step decreases the objective
    lexicographically, so it does not cycle (barring exact ties).

    Returns the optimal x, or None when it does not terminate within ``pd_rounds`` rounds and
    ``max_steps`` steps (default 3 n + 10; or, with ``exact``, when the force error is not zero).
    """
    n = x.size
    scale = float(abs(x).max())
    if not scale > 0.0:
        finite = np.concatenate([abs(lb[lb > -np.inf]), ub[ub < np.inf]])
        scale = float(finite.max()) if finite.size else 1.0
        scale = scale if scale > 0.0 else 1.0
    pmax = float(abs(P).max()) if P.size else 0.0
    tols = (
        1e-12 * scale,  # xtol: on the limits
        1e-9 * (float(abs(P.T @ p).max()) + pmax * pmax * scale),  # primary multipliers
        1e-7 * max(float(abs(g2).max()), float(abs(H2 @ x).max()), 1e-300),  # secondary ones
        1e-10 * (float(abs(p).max()) + pmax * scale),  # primary residual of the free rows
    )
    xtol = tols[0]
    guess_tol = 1e-5 * scale
    hi0 = x >= ub - guess_tol
    lo0 = x <= lb + guess_tol
    if zdual is not None:
        ztol = 1e-6 * max(float(abs(zdual).max()), 1e-300)
        hi0 |= zdual > ztol
        lo0 |= zdual < -ztol
        hi0 &= ub < np.inf
        lo0 &= lb > -np.inf
    lo0 &= ~hi0

    # phase 1: primal–dual active set
    hi, lo = hi0.copy(), lo0.copy()
    for _ in range(pd_rounds):
        xb = np.where(hi, ub, lb)
        ws = _lex_working_set(P, p, H2, g2, xb, hi, lo, ideal_z, tols)
        if ws is None:
            break
        xt, nu, f, a = ws
        xf = xt.take(f)
        up = xf > ub.take(f) + xtol
        down = xf < lb.take(f) - xtol
        bad = _lex_wrong_sign(P, p, H2, g2, xt, nu, a, hi, tols)
        if not (up.any() or down.any() or bad.any()):
            return _lex_done(P, p, xt, lb, ub, exact)
        hi[f[up]] = True
        lo[f[down]] = True
        if bad.any():
            freed = a[bad]
            hi[freed] = False
            lo[freed] = False

    # phase 2: primal active set from the backend's answer
    hi, lo = hi0, lo0
    x = np.minimum(np.maximum(x, lb), ub)
    x[hi] = ub[hi]
    x[lo] = lb[lo]
    for _ in range(max_steps or 3 * n + 10):
        ws = _lex_working_set(P, p, H2, g2, x, hi, lo, ideal_z, tols)
        if ws is None:
            return None
        xt, nu, f, a = ws
        if f.size:
            xf0 = x.take(f)
            step = xt.take(f) - xf0
            with np.errstate(divide="ignore", invalid="ignore"):
                room = np.where(
                    step > xtol,
                    (ub.take(f) - xf0) / step,
                    np.where(step < -xtol, (lb.take(f) - xf0) / step, np.inf),
                )
            j = int(np.argmin(room))
            if room[j] < 1.0:  # blocked by a limit: move to it and hold that torque there
                x[f] = xf0 + max(float(room[j]), 0.0) * step
                i = f[j]
                if step[j] > 0:
                    hi[i] = True
                    x[i] = ub[i]
                else:
                    lo[i] = True
                    x[i] = lb[i]
                continue
            x = xt
        if not a.size:
            return _lex_done(P, p, x, lb, ub, exact)
        g = _lex_wrong_sign(P, p, H2, g2, x, nu, a, hi, tols, worst=True)
        if g is None:
            return _lex_done(P, p, x, lb, ub, exact)
        hi[g] = False
        lo[g] = False
    return None


def _lex_working_set(P, p, H2, g2, x, hi, lo, ideal_z, tols):
    """The lexicographic optimum for a working set: (x, ν, free, held) or None.

    Held torques keep their value in x (at a limit). The free ones minimise the primary over
    their subspace, x_f = P_f⁺ b, then the secondary in the null space of P_f. When P_f has full
    row rank this is the KKT system [H₂ P_fᵀ; P_f 0] [x_f; ν] = [−lin; b] (the free torques make
    the primary exact); otherwise a least-squares solve by an SVD of P_f.
    """
    fixed = hi | lo
    f = np.flatnonzero(~fixed)
    a = np.flatnonzero(fixed)
    m = P.shape[0]
    nf = f.size
    xt = x.copy()
    if not nf:
        return xt, np.zeros(m), f, a
    if ideal_z is not None and not a.size:
        return ideal_z.copy(), np.zeros(m), f, a  # the unconstrained optimum, in closed form
    xa = x.take(a)
    b = p - P.take(a, 1) @ xa
    Pf = P.take(f, 1)
    H2f = H2.take(f, 0)
    H2ff = H2f.take(f, 1)
    lin = H2f.take(a, 1) @ xa
    lin += g2.take(f)
    sol = None
    if nf >= m:
        K = np.zeros((nf + m, nf + m))
        K[:nf, :nf] = H2ff
        K[:nf, nf:] = Pf.T
        K[nf:, :nf] = Pf
        rhs = np.empty(nf + m)
        rhs[:nf] = -lin
        rhs[nf:] = b
        _, _, sol, info = dgesv(K, rhs)
        if info != 0 or not np.isfinite(sol).all() or float(abs(Pf @ sol[:nf] - b).max()) > tols[3]:
            sol = None
    if sol is not None:
        xf, nu = sol[:nf], sol[nf:]
    else:  # rank-deficient P_f: least squares, then f₂ in its null space
        Uf, sf, Vtf = np.linalg.svd(Pf, full_matrices=True)
        r = int(np.count_nonzero(sf > 1e-12 * sf[0])) if sf.size and sf[0] > 0 else 0
        Ur, Vr = Uf[:, :r], Vtf[:r]
        xf = Vr.T @ ((Ur.T @ b) / sf[:r])
        if r < nf:
            Z = Vtf[r:].T
            _, y, info = dposv(Z.T @ H2ff @ Z, Z.T @ (H2ff @ xf + lin), lower=0)
            if info != 0:
                return None
            xf -= Z @ y
        nu = -(Ur @ ((Vr @ (H2ff @ xf + lin)) / sf[:r]))
    if not np.isfinite(xf).all():
        return None
    xt[f] = xf
    return xt, nu, f, a


def _lex_wrong_sign(P, p, H2, g2, x, nu, a, hi, tols, worst=False):
    """Held torques whose multiplier has the wrong sign (a boolean mask over ``a``), or with
    ``worst`` the index of the worst one (primary multipliers first), None if there is none."""
    tol1, tol2 = tols[1], tols[2]
    Pa = P.take(a, 1)
    g1a = Pa.T @ (P @ x - p)
    strong = abs(g1a) > tol1
    g2a = H2.take(a, 0) @ x + g2.take(a) + Pa.T @ nu
    sign = np.where(hi.take(a), 1.0, -1.0)  # wrong: the gradient points into the box
    s1 = sign * g1a
    s2 = sign * g2a
    bad1 = strong & (s1 > tol1)
    bad2 = ~strong & (s2 > tol2)
    if not worst:
        return bad1 | bad2
    if bad1.any():
        return a[int(np.argmax(np.where(bad1, s1, -np.inf)))]
    if bad2.any():
        return a[int(np.argmax(np.where(bad2, s2, -np.inf)))]
    return None


def _lex_done(P, p, x, lb, ub, exact):
    if exact and float(abs(P @ x - p).max()) > 1e-9 * max(float(abs(p).max()), 1e-300):
        return None
    return np.minimum(np.maximum(x, lb), ub)


def polish_weighted(H, g, lb, ub, Aeq, beq, x, zdual, ideal_z, max_rounds: int = 8):
    """Exact solution of the QP for the backend's active set, verified by the KKT conditions.

    The backend's answer x (and box duals zdual, if any) gives a first guess of the limits at
    their bound; the free torques are then solved exactly from the KKT system and the guess is
    corrected primal–dual active-set style (free torques beyond a limit are fixed at it; fixed ones
    whose multiplier has the wrong sign are freed) until the KKT conditions hold.

    Returns (x, active indices) or None when no verified active set was found within
    ``max_rounds``. Works on the scaled problem (unit-diagonal H, O(1) x): tolerances are relative.
    """
    scale = float(abs(x).max())
    gscale = max(float(abs(g).max()), float(abs(H @ x).max()))
    if not scale > 0.0:  # x = 0: the scale of the bounds
        finite = np.concatenate([abs(lb[lb > -np.inf]), ub[ub < np.inf]])
        scale = float(finite.max()) if finite.size else 1.0
        scale = scale if scale > 0.0 else 1.0
    if not gscale > 0.0:
        gscale = 1.0
    guess_tol = 1e-5 * scale
    hi = x >= ub - guess_tol
    lo = x <= lb + guess_tol
    if zdual is not None:
        ztol = 1e-6 * gscale
        hi |= zdual > ztol
        lo |= zdual < -ztol
        hi &= ub < np.inf
        lo &= lb > -np.inf
    lo &= ~hi
    xtol = 1e-9 * scale
    gtol = 1e-7 * gscale
    meq = 0 if Aeq is None else Aeq.shape[0]
    for _ in range(max_rounds):
        fixed = hi | lo
        if not fixed.any():
            if ideal_z is not None:
                xs = ideal_z  # the unconstrained optimum, in closed form
            elif meq:
                xs = kkt_solve(H, g, Aeq, beq, np.arange(g.size), np.zeros(0, dtype=int), np.zeros(g.size))
                if xs is None:
                    return None
                xs = xs[0]
            else:
                _, xs, info = dposv(H, -g, lower=0)
                if info != 0:
                    return None
            if (xs > ub + xtol).any() or (xs < lb - xtol).any():
                hi = xs > ub
                lo = xs < lb
                continue
            return np.minimum(np.maximum(xs, lb), ub), np.zeros(0, dtype=int)
        f = np.flatnonzero(~fixed)
        a = np.flatnonzero(fixed)
        xs = np.where(hi, ub, lb)
        if meq:
            out = kkt_solve(H, g, Aeq, beq, f, a, xs)
            if out is None:
                return None
            xs, lam = out
        elif f.size:
            Hf = H.take(f, 0)
            rhs = Hf.take(a, 1) @ xs.take(a)
            rhs += g.take(f)
            _, xf, info = dposv(Hf.take(f, 1), rhs, lower=0)
            if info != 0:
                return None
            xs[f] = -xf
        xf = xs.take(f)
        up = xf > ub.take(f) + xtol
        down = xf < lb.take(f) - xtol
        grad = H.take(a, 0) @ xs
        grad += g.take(a)
        if meq:
            grad += Aeq.take(a, 1).T @ lam
        # at an upper limit the gradient must point up (≤ 0), at a lower one down (≥ 0)
        wrong = np.where(hi.take(a), grad > gtol, grad < -gtol)
        if not (up.any() or down.any() or wrong.any()):
            if not np.isfinite(xf).all():
                return None
            np.minimum(np.maximum(xs, lb, out=xs), ub, out=xs)
            return xs, a
        if wrong.any():
            freed = a[wrong]
            hi[freed] = False
            lo[freed] = False
        hi[f[up]] = True
        lo[f[down]] = True
    return None


def kkt_solve(H, g, Aeq, beq, f, a, xs):
    """Free variables and equality multipliers of the KKT system for a fixed active set."""
    nf, meq = f.size, Aeq.shape[0]
    K = np.zeros((nf + meq, nf + meq))
    K[:nf, :nf] = H.take(f, 0).take(f, 1)
    Af = Aeq.take(f, 1)
    K[:nf, nf:] = Af.T
    K[nf:, :nf] = Af
    rhs = np.empty(nf + meq)
    rhs[:nf] = -(g.take(f) + H.take(f, 0).take(a, 1) @ xs.take(a))
    rhs[nf:] = beq - Aeq.take(a, 1) @ xs.take(a)
    sol = None
    if nf >= meq:
        try:
            sol = np.linalg.solve(K, rhs)
        except np.linalg.LinAlgError:
            sol = None
    if sol is None or not np.isfinite(sol).all():  # fewer free torques than force rows
        sol = np.linalg.lstsq(K, rhs, rcond=1e-12)[0]
    xs = xs.copy()
    xs[f] = sol[:nf]
    scale = max(1.0, float(abs(xs).max()))
    eq_tol = 1e-9 * max(float(abs(beq).max()), float(abs(Aeq).max()) * scale, 1e-300)
    if not np.isfinite(sol).all() or float(abs(Aeq @ xs - beq).max()) > eq_tol:
        return None
    return xs, sol[nf:]


# ---------------------------------------------------------------------- a certificate (cheap)
def lexicographic_certificate(P, p, H2, g2, lb, ub, x, tol: float, gap_tol: float = 1e-8) -> str:
    """Why x is not a KKT point of the lexicographic problem of :func:`polish_lexicographic` at
    the relative tolerance ``tol``, or "" when explicit multipliers certify that it is.

    The bounded path's check (:mod:`wbc.control.qp`) of an answer no exact method settled on, on
    the torques (the residuals relative to the scales of ``Solution.check``),
    in O(k m²) instead of the bounded least-squares fits of
    :func:`wbc.control.optimality.lexicographic_kkt` (and without loading ``scipy.optimize``).
    The multipliers are chosen, not fitted, so it is at least as strict: level 1, the primary
    gradient P_iᵀ (P x − p) is zero (to ``tol`` of its scale) on the free torques and points out
    of the box on the held ones; those it holds strictly stay fixed; level 2, ν is the
    least-squares multiplier of the force rows, whose secondary gradient ∇f₂ + Pᵀ ν must then
    vanish on the free torques, and on the held torques the primary does not hold point out of
    the box. And the
    force error: f₁(x) − min f₁ is at most the Frank–Wolfe gap −Σᵢ min(g₁ᵢ (lᵢ − xᵢ), g₁ᵢ (uᵢ − xᵢ))
    (f₁ convex), which must be at most ``gap_tol`` × f₁(x) (1e-8: the force error within 5e-9 of
    the optimum's, relative) or at rounding level (1e-12 of ‖p‖² and of the primary's scale) —
    the relative residuals alone do not bound it along the weak directions of P (near a singular
    pose). Level 2's multipliers are least squares over P's rows and the held torques, with the
    rank cut of ``Solution.check`` (1e-12 of the largest singular value).
    """
    scale = max(float(abs(x).max(initial=0.0)), 1e-300)
    near = 1e-9 * max(scale, float(abs(np.concatenate((lb[lb > -np.inf], ub[ub < np.inf]))).max(initial=0.0)))
    at_up = x >= ub - near
    at_lo = (x <= lb + near) & ~at_up
    sign = np.where(at_up, 1.0, np.where(at_lo, -1.0, 0.0))
    free = sign == 0.0
    # a torque whose limits are equal is a constant: its multipliers have either sign
    locked = np.isfinite(lb) & np.isfinite(ub) & (ub - lb <= near)
    r = P @ x - p
    g1 = P.T @ r
    scale1 = max(_row_sum(P.T @ P) * scale, float(abs(P.T @ p).max(initial=0.0)), 1e-300)
    t1 = tol * scale1
    if free.any() and float(abs(g1[free]).max()) > t1:
        return f"primary gradient {float(abs(g1[free]).max()) / scale1:.3g} on a free torque"
    out1 = -sign * g1  # > 0: the primary pushes the held torque against its limit
    if (out1[~free & ~locked] < -t1).any():
        return "a primary multiplier of the wrong sign"
    # the Frank–Wolfe gap: f₁(x) − min f₁ ≤ −Σᵢ min(g₁ᵢ (lᵢ − xᵢ), g₁ᵢ (uᵢ − xᵢ)) (convexity),
    # a bound on the force error still to gain that the relative residuals above do not give
    # along the weak directions of P (a singular pose: X rank deficient)
    with np.errstate(invalid="ignore"):
        drop = np.minimum(g1 * (lb - x), g1 * (ub - x))
    drop = drop[np.isfinite(drop)]
    f1 = 0.5 * float(r @ r)
    fw = -float(drop.sum()) if drop.size else 0.0
    if fw > max(gap_tol * f1, 1e-12 * max(float(p @ p), scale1 * scale), 1e-300):  # (rounding)
        return f"the force error may still drop by {fw:.3g} (of {f1:.3g}; Frank–Wolfe gap)"
    fixed = (out1 > t1) | locked
    # level 2: ∇f₂ + Pᵀ ν + Σ μᵢ eᵢ = 0 over the held torques (μ free where the primary holds the
    # torque, of the sign that pushes against the limit elsewhere); ν, μ the least-squares
    # multipliers with the rank cut of ``Solution.check`` (1e-12 of the largest singular value)
    g2x = H2 @ x + g2
    held = np.flatnonzero(~free)
    scale2 = max(_row_sum(H2) * scale, float(abs(g2).max(initial=0.0)), 1e-300)
    t2 = tol * scale2
    weak = held[~fixed[held]]
    cols = list(held)
    m = P.shape[0]
    for _ in range(weak.size + 1):
        # least squares over [Pᵀ, e_cols]; a weak held torque of the wrong sign leaves the
        # columns (its multiplier 0: its gradient must then vanish), the worst first
        a = np.hstack((P.T, np.eye(x.size)[:, cols]))
        u, sv, vt = np.linalg.svd(a, full_matrices=False)
        keep = sv > 1e-12 * sv[0] if sv.size and sv[0] > 0.0 else np.zeros(sv.size, dtype=bool)
        coef = vt[keep].T @ ((u[:, keep].T @ -g2x) / sv[keep])
        res = g2x + a @ coef
        mu = coef[m:]
        idx = np.asarray(cols, dtype=int)
        bad = np.flatnonzero(np.isin(idx, weak) & (sign[idx] * mu < -t2))
        if not bad.size:
            break
        cols.pop(int(bad[np.argmin(sign[idx[bad]] * mu[bad])]))
    else:
        return "a secondary multiplier of the wrong sign"
    if float(abs(res).max(initial=0.0)) > t2:
        return f"secondary gradient {float(abs(res).max()) / scale2:.3g} left by the multipliers"
    return ""


def _row_sum(a) -> float:
    """‖a‖∞ of a matrix (the largest absolute row sum), the scale of the KKT check's residuals."""
    return float(np.abs(a).sum(axis=1).max(initial=0.0))
