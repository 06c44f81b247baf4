"""The KKT check of the QP controllers' results (``Solution.check`` / ``is_optimal``): it accepts
the controllers' optima and rejects perturbed, non-optimal torques, on small problems with known
optima and on the controllers' own answers."""

from __future__ import annotations

import numpy as np
import pytest

from wbc.control.optimality import lexicographic_kkt, qp_kkt

TOL = 1e-6
NONE = np.zeros((0, 2)), np.zeros(0)


# ---------------------------------------------------------------- small problems, known optima
def test_box_qp_optimum_passes_and_moved_points_fail():
    """min ½‖x‖² − 2 x₁ − ½ x₂ over [−1, 1]²: the optimum is (1, 0.5), x₁ held by its limit."""
    H, g = np.eye(2), np.array([-2.0, -0.5])
    lo, hi = -np.ones(2), np.ones(2)
    ok = qp_kkt(H, g, *NONE, lo, hi, np.array([1.0, 0.5]), TOL)
    assert (
        ok.optimal and ok.reason == "" and max(ok.primal_residual, ok.dual_residual, ok.duality_gap) < 1e-12
    )
    inside = qp_kkt(H, g, *NONE, lo, hi, np.array([0.99, 0.5]), TOL)  # off the limit it holds
    assert not inside.optimal and inside.duality_gap > TOL
    free = qp_kkt(H, g, *NONE, lo, hi, np.array([1.0, 0.49]), TOL)  # the free coordinate moved
    assert not free.optimal and free.dual_residual > TOL
    wrong = qp_kkt(H, -g, *NONE, lo, hi, np.array([1.0, 0.5]), TOL)  # a limit that pushes the wrong way
    assert not wrong.optimal and wrong.dual_residual > 0.1
    out = qp_kkt(H, g, *NONE, lo, hi, np.array([1.01, 0.5]), TOL)  # beyond the limit
    assert not out.optimal and out.primal_residual > TOL and out.limit_violation == pytest.approx(0.01)


def test_inequality_rows_count_in_the_check():
    """min ½‖x‖² − x₁ − x₂ s.t. x₁ + x₂ ≤ 1: the optimum is (0.5, 0.5)."""
    H, g = np.eye(2), -np.ones(2)
    G, u = np.ones((1, 2)), np.ones(1)
    inf = np.full(2, np.inf)
    assert qp_kkt(H, g, G, u, -inf, inf, np.array([0.5, 0.5]), TOL).optimal
    along = qp_kkt(H, g, G, u, -inf, inf, np.array([0.4, 0.6]), TOL)  # on the row, not optimal
    assert not along.optimal and along.dual_residual > TOL
    beyond = qp_kkt(H, g, G, u, -inf, inf, np.array([0.6, 0.6]), TOL)
    assert not beyond.optimal and beyond.cone_violation == pytest.approx(0.2)


def test_lexicographic_second_level_decides_among_the_force_optima():
    """min (x₁ + x₂ − 1)² then ‖x‖²: every point of x₁ + x₂ = 1 is primary-optimal, (0.5, 0.5)
    alone is optimal; with x₁ ≤ 0.2 the optimum is (0.2, 0.8), held by the secondary term only."""
    P, p = np.ones((1, 2)), np.ones(1)
    H2, g2 = np.eye(2), np.zeros(2)
    lo, hi = np.full(2, -10.0), np.full(2, 10.0)
    assert lexicographic_kkt(P, p, H2, g2, lo, hi, np.array([0.5, 0.5]), TOL).optimal
    tie = lexicographic_kkt(P, p, H2, g2, lo, hi, np.array([0.3, 0.7]), TOL)
    assert not tie.optimal and "secondary" in tie.reason and "primary" not in tie.reason
    short = lexicographic_kkt(P, p, H2, g2, lo, hi, np.array([0.45, 0.45]), TOL)
    assert not short.optimal and "primary" in short.reason
    hi = np.array([0.2, 10.0])
    assert lexicographic_kkt(P, p, H2, g2, lo, hi, np.array([0.2, 0.8]), TOL).optimal
    assert not lexicographic_kkt(P, p, H2, g2, lo, hi, np.array([0.1, 0.9]), TOL).optimal
    # exact: P x = p is a constraint; a point off it fails on the primal residual
    exact = lexicographic_kkt(P, p, H2, g2, lo, hi, np.array([0.2, 0.7]), TOL, exact=True)
    assert not exact.optimal and exact.primal_residual > TOL
