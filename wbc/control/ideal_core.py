"""The paper's ideal mapping (Eq. 24–25) on terms already computed: the controllers' per-step path.

:func:`ideal_from_terms` is :func:`wbc.control.mappings.ideal_torques` without the argument
checks and the per-state terms (:class:`~wbc.dynamics.task_terms.TaskTerms` in hand);
:func:`ideal_from_gram` the same with the Gram factor of D given. The mapping itself — the
minimum acceleration-energy torques that produce F, plus the Φ-orthogonal null-space part of Γ₀ —
and its damped form are derived in :mod:`wbc.control.mappings`. Both the free-floating and the
contact mappings (:mod:`wbc.control.contact_mappings`, which uses it without contacts) call this
module.
"""

from __future__ import annotations

from math import isfinite

import numpy as np
from scipy.linalg.lapack import dpotrs as _potrs

from wbc.dynamics.task_terms import DEFAULT_RCOND, TaskTerms
from wbc.exceptions import InvalidInputError
from wbc.util import linalg
from wbc.util.validation import as_vector

__all__ = ["ideal_from_gram", "ideal_from_terms"]


def ideal_from_terms(
    t: TaskTerms,
    force,
    tau0=None,
    damping: float = 0.0,
    rcond: float = DEFAULT_RCOND,
    *,
    check_tau0: bool = True,
) -> np.ndarray:
    """:func:`ideal_torques` on terms already computed (the controllers' per-step path).

    ``damping`` and ``rcond`` are taken as valid numbers; ``force`` and ``tau0`` are checked
    (shape, finite) as in :func:`ideal_torques` (``check_tau0=False``: Γ₀ is a float64 k-vector
    computed from validated terms; a non-finite one still raises, as an overflow).

    Raises:
        RankDeficientError: X is rank deficient and ``damping`` is 0.
        InvalidInputError: a bad force or Γ₀.
    """
    force = _finite(force, t.jacobian.shape[0], "force")
    if tau0 is not None and (check_tau0 or type(tau0) is not np.ndarray):
        tau0 = _finite(tau0, t.robot.num_actuated, "tau0")
    if damping == 0:
        lg, rc = t._gram
        if lg is None or rc < rcond:
            t.check_rank(rcond)  # raises, with the rank and condition number
        tau = ideal_from_gram(t, lg, force, tau0)
    else:
        tau = _ideal(t, force, tau0, damping)
    if not isfinite(float(tau.dot(tau))) and not np.isfinite(tau).all():
        # the inputs are finite but an intermediate overflowed: the mapping is linear in
        # (F, Γ₀), so solve at unit scale and scale back
        with np.errstate(over="ignore", invalid="ignore"):
            scale = max(
                float(np.abs(force).max(initial=0.0)),
                0.0 if tau0 is None else float(np.abs(tau0).max(initial=0.0)),
            )
            tau = _ideal(t, force / scale, None if tau0 is None else tau0 / scale, damping) * scale
        _check_overflow(tau, "the ideal torques", force=force, tau0=tau0)
    return tau


_F64 = np.dtype(np.float64)


def _finite(value, size: int, what: str) -> np.ndarray:
    """``as_vector`` with a fast path for a finite float64 vector of the right shape (not copied:
    the mappings do not modify their inputs)."""
    if (
        type(value) is np.ndarray
        and value.dtype == _F64
        and value.shape == (size,)
        and isfinite(value.dot(value))
    ):  # finite only when every entry is (else: the full check)
        return value
    return as_vector(value, size, what)


def ideal_from_gram(t: TaskTerms, lg: np.ndarray, force: np.ndarray, tau0: np.ndarray | None) -> np.ndarray:
    """The ideal torques Γ_a = (Jᵏ)ᵀ F + (Nᵏ)ᵀ Γ₀ (Eq. 24–25) of X of full rank, without checks.

    Γ = Γ₀ + Ĵᵀ G⁻¹ (Λ⁻¹ F − Y_aᵀ Γ₀), G = Dᵀ D = Ĵ Y_a with ``lg`` its lower Cholesky factor L_G
    (``t._gram[0]``). The same torques as the form of the module doc: L_M D = M Y_a = Ĵᵀ and
    Dᵀ L_M⁻¹ = Y_aᵀ, so L_M [D G⁻¹ Λ⁻¹ F + (I − D G⁻¹ Dᵀ) L_M⁻¹ Γ₀] = Ĵᵀ G⁻¹ Λ⁻¹ F + Γ₀ − Ĵᵀ G⁻¹ Y_aᵀ Γ₀.

    The per-step path of the controllers and of :func:`ideal_from_terms`: ``force`` (m; N or N·m)
    and ``tau0`` (k; N or N·m, or None for zero) are float64 vectors of the right shape, taken as
    they are (a non-finite result is the caller's to check). One compiled call
    (:meth:`wbc._fused.FusedCore.ideal`) when the terms come from the compiled core and ``lg`` is
    its factor of G. Returns Γ_a (k; N or N·m).
    """
    if tau0 is not None and tau0.shape[0] == force.shape[0]:
        # k = m and X has full rank (the exact path): its null space is {0}, so (Nᵏ)ᵀ Γ₀ = 0
        # exactly; the formula would leave rounding of order ε‖Γ₀‖ instead
        tau0 = None
    fused = t.__dict__.get("_fused")
    if fused is not None and lg is not None and lg is fused.gram_factor:
        return fused.ideal(force, tau0)
    # (ndarray.dot: the same products as @, bit for bit, without the matmul dispatch)
    xdd = t.inverse_task_inertia.dot(force)  # desired task acceleration Λ⁻¹ F
    if tau0 is not None:
        xdd -= t._ya.T.dot(tau0)
    w, _ = _potrs(lg, xdd, 1)  # lower=1 (positional: keywords cost ~0.2 µs a call)
    tau = t._jhat_t.dot(w)
    if tau0 is not None:
        tau += tau0
    return tau


def _ideal(t: TaskTerms, force: np.ndarray, tau0: np.ndarray | None, damping: float) -> np.ndarray:
    """Γ_a = L_M [ D (DᵀD)⁻¹ Λ⁻¹ F + (I − P_D) L_M⁻¹ Γ₀ ] (damped when ``damping > 0``)."""
    d = t.actuated_task_map  # k × m
    xdd = t.inverse_task_inertia @ force  # desired task acceleration Λ⁻¹ F
    if damping == 0:
        lg = t.gram_cholesky[0]
        y = d @ linalg.cho_solve(lg, xdd)  # (Dᵀ)⁺ ẍ = D (DᵀD)⁻¹ ẍ
    else:
        g = d.T @ d
        lam2 = damping * damping * max(float(np.trace(g)), 1e-300)
        y = d @ np.linalg.solve(g + lam2 * np.eye(g.shape[0]), xdd)
    lm = t.actuated_inertia_cholesky  # R = L_M⁻¹
    if tau0 is not None and damping == 0 and d.shape[0] == d.shape[1]:
        tau0 = None  # D square and invertible: I − P_D = 0, Γ₀ contributes nothing (as ideal_from_gram)
    if tau0 is not None:
        r_tau0 = linalg.tri_solve(lm, tau0, lower=True)
        if damping == 0:
            y += r_tau0 - d @ linalg.cho_solve(t.gram_cholesky[0], d.T @ r_tau0)
        else:
            g = d.T @ d
            y += r_tau0 - d @ np.linalg.lstsq(g, d.T @ r_tau0, rcond=None)[0]
    return lm @ y  # Γ = R⁻¹ y


def _check_overflow(value: np.ndarray, what: str, **inputs) -> None:
    """Raise InvalidInputError when finite inputs gave a non-finite result (float64 overflow)."""
    if np.isfinite(value).all():
        return
    sizes = ", ".join(
        f"max |{name}| = {float(np.abs(x).max(initial=0.0)):.3g}"
        for name, x in inputs.items()
        if x is not None
    )
    raise InvalidInputError(
        f"{what} overflow float64 ({sizes}): the inputs are finite but too large for this "
        "configuration; scale them down (forces in N or N·m, torques in N or N·m)"
    )
