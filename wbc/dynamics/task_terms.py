"""Per-state dynamics terms, computed once per (configuration, task) and shared by every mapping.

Notation of the paper:

====================  ============================================  ===================
paper                 meaning                                       attribute
====================  ============================================  ===================
A                     joint-space inertia (CRBA), nv × nv           ``mass_matrix``
L                     its Cholesky factor, A = L Lᵀ                 ``cholesky``
J                     task Jacobian (rows of the frame Jacobian)    ``jacobian``
Λ = (J A⁻¹ Jᵀ)⁻¹      task-space inertia, Eq. 19                    ``task_inertia``
J̄ = A⁻¹ Jᵀ Λ          dynamically consistent inverse of J, Eq. 19   ``jbar``
S                     selection of actuated coordinates, Eq. 21     ``robot.selection``
Φ = S A⁻¹ Sᵀ          inverse inertia seen by the actuators         ``actuated_inverse_inertia``
X = J̄ᵀ Sᵀ             actuated torque → end-effector force, Eq. 23  ``torque_to_force``
J*                    generalized Jacobian, Eq. 6 / A.8             ``generalized_jacobian``
N_mᵀ                  momentum null-space projector, Eq. A.5/A.7    ``momentum_projector``
====================  ============================================  ===================

No explicit inverse of A is formed: every A⁻¹ product is a Cholesky solve. The computation rests on
three small factorisations (raw LAPACK, :mod:`wbc.util.linalg`):

* A = L Lᵀ, and Y = A⁻¹ Jᵀ (nv × m), so that Λ⁻¹ = J Y and X = Λ Y_aᵀ (Y_a: actuated rows);
* M = Φ⁻¹ = A_aa − A_ab A_bb⁻¹ A_ba (the Schur complement of the passive block, k × k, positive
  definite) = L_M L_Mᵀ. With R = L_M⁻¹ one has Rᵀ R = Φ, i.e. ‖R Γ‖² = Γᵀ Φ Γ is the acceleration
  energy of the torques Γ;
* D = L_Mᵀ Y_a (k × m), so that X = Λ Dᵀ R, the task acceleration of Γ is ẍ = Dᵀ (R Γ), and the
  rank of X is the rank of D; G = Dᵀ D = L_G L_Gᵀ (m × m) and L_G has the singular values of D.

The terms are lazily evaluated (``functools.cached_property``): a mapping pays only for what it
uses, and a second mapping at the same state reuses what the first computed.

Where the extension :mod:`wbc._fused` is built (``COMPILED``; Cython, built by ``pip install``), a
floating- or fixed-base robot's terms come from one compiled call instead: a tree-sparse
factorization of A (no dense L), Y, Λ⁻¹, Ĵᵀ, G and their factors; the dense L and what is read off
it (C, D, L_M) are then computed on demand. Otherwise, or with the environment variable
``WBC_PURE_PYTHON=1``, everything comes from the NumPy/LAPACK code of this module. Both give the
same terms to rounding (tests/test_fused.py).
"""

from __future__ import annotations

from math import isfinite

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike
from scipy.linalg.lapack import dpotrf as _potrf
from scipy.linalg.lapack import dpotrs as _potrs
from scipy.linalg.lapack import dtrcon as _trcon
from scipy.linalg.lapack import dtrtri as _trtri

from wbc._native import COMPILED, _fused  # noqa: F401  (COMPILED is re-exported)
from wbc.exceptions import ModelError, RankDeficientError, UndefinedMappingError
from wbc.model.robot import Robot
from wbc.model.task import Task
from wbc.model.task_stack import TaskStack, as_task
from wbc.util import linalg
from wbc.util.linalg import trtrs as _trtrs  # BLAS-backed: one thread for small solves

DEFAULT_RCOND = 1e-7
"""Reciprocal condition number of X (in its mass-normalised form D) below which X = J̄ᵀSᵀ counts as
rank deficient. The mapping solves with the Gram matrix DᵀD, whose condition number is the square
of D's: beyond 1e7 the solve would lose every significant digit."""


class cached_property:  # noqa: N801 - a drop-in for functools.cached_property
    """Evaluated on first access and stored in the instance ``__dict__`` (a non-data descriptor, so
    later reads are plain attribute lookups). ``functools.cached_property`` does the same but, on
    Python 3.11, takes a lock on every first access: ~1 µs each, a dozen per control step."""

    def __init__(self, fn):
        self.fn, self.name, self.__doc__ = fn, fn.__name__, fn.__doc__

    def __set_name__(self, owner, name):
        self.name = name

    def __get__(self, obj, cls=None):
        if obj is None:
            return self
        value = obj.__dict__[self.name] = self.fn(obj)
        return value


def _task_index(robot: Robot, task: Task) -> tuple[int, slice | list[int]]:
    """(frame id, rows of the 6-D frame Jacobian: a slice when contiguous), cached per robot."""
    cache = robot.state_cache
    hit = cache.task_index.get(id(task))
    if hit is not None and hit[0] is task:  # the same (immutable) task object
        return hit[1]
    frame = robot.frame_id(task.frame)
    rows = list(task.rows)
    sel = slice(rows[0], rows[-1] + 1) if rows == list(range(rows[0], rows[-1] + 1)) else rows
    cache.remember_task(task, frame, sel)
    return frame, sel


class TaskTerms:
    """Dynamics terms of ``robot`` at configuration ``q`` (and velocity ``v``) for ``task``.

    Build with :func:`compute_terms` (which caches the last state per robot) rather than directly.

    Args:
        robot: the robot.
        q: configuration (nq), already validated.
        task: the task.
        v: velocity (nv, rad/s or m/s), optional; needed only for ``nonlinear_effects``.
    """

    def __init__(self, robot: Robot, q: np.ndarray, task: Task, v: np.ndarray | None = None):
        self.robot = robot
        self.task = task
        self.q = q
        self.v = v
        model, data = robot.model, robot.data
        if type(task) is TaskStack:  # J = [J₁; J₂; …]: the stacked task (wbc.model.task_stack)
            self._init_stack(robot, q, task)
            return
        hit = robot.state_cache.last_task  # (task, frame, rows) of the last task asked for
        if hit is not None and hit[0] is task:
            frame, rows = hit[1], hit[2]
        else:
            frame, rows = _task_index(robot, task)
            robot.state_cache.use_task(task, frame, rows)
        a = pin.crba(model, data, q)
        if a.base is not None:  # a view of data.M (older bindings): keep our own copy
            a = a.copy()
        # only the upper triangle of ``a`` is read (Pinocchio's CRBA fills the upper triangle;
        # depending on the version the strictly lower part is mirrored or stale)
        self._a_upper = a
        J6 = pin.computeFrameJacobian(model, data, q, frame, _LWA)
        if J6.ndim == 1:  # Pinocchio returns shape (6,) when nv = 1
            J6 = J6.reshape(6, model.nv)
        # rows of a fresh array the bindings return (a view: nothing else holds J6)
        self.jacobian: np.ndarray = (
            J6[rows]
            if type(rows) is slice and J6.base is None
            else J6[rows].copy()
            if type(rows) is slice
            else J6[rows]
        )
        """J, task rows of the frame Jacobian in LOCAL_WORLD_ALIGNED, m × nv."""
        self.frame_placement: pin.SE3 = pin.updateFramePlacement(model, data, frame)  # a copy
        """World placement of the task frame at q."""
        # a floating base (passive coordinates first) or a fixed base: everything is read off
        # one Cholesky factor of A
        self._fast = fast = robot._fast_terms
        # the core in compiled code (Y, Λ⁻¹, Ĵᵀ, G and their factors; the dense Cholesky factor
        # of A and what is read off it, on demand)
        self._compiled = fast and robot._dof_tree is not None

    def _init_stack(self, robot: Robot, q: np.ndarray, stack: TaskStack) -> None:
        """The rest of ``__init__`` for a task stack: J is the row concatenation of the tasks'
        Jacobians (list order); ``frame_placement`` is the first task's."""
        model, data = robot.model, robot.data
        self._a_upper = pin.crba(model, data, q).copy()
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        blocks = []
        for t in stack.tasks:
            frame, rows = _task_index(robot, t)
            blocks.append(pin.getFrameJacobian(model, data, frame, _LWA).reshape(6, model.nv)[rows])
        self.jacobian = np.vstack(blocks)
        self.frame_placement = data.oMf[robot.frame_id(stack.frame)].copy()
        self._fast = fast = robot._fast_terms
        # the compiled core takes 1 to 6 task rows; a taller stack runs on the pure-Python path
        self._compiled = fast and robot._dof_tree is not None and self.jacobian.shape[0] <= 6

    def __getstate__(self) -> dict:
        """Pickling and copies: the compiled core (raw buffers) is left out; what it computed stays
        in the cache, and the rest comes from the pure-Python code on demand."""
        state = self.__dict__.copy()
        state.pop("_fused", None)
        return state

    def _core(self) -> None:
        """The terms every controller needs, at once (a floating or fixed base). Compiled: Y, Λ⁻¹,
        Ĵᵀ, G and the factors of Λ⁻¹ and G (:func:`wbc._fused.core`). Pure Python: L, C = L⁻¹Jᵀ,
        Y = A⁻¹Jᵀ = L⁻ᵀC, D = C_a, Λ⁻¹ = CᵀC, G = DᵀD and its factor, Ĵᵀ = L_M D."""
        if self._compiled:  # one compiled call (wbc._fused): no dense factor of A
            robot = self.robot
            if _fused.core(
                self._a_upper, self.jacobian, robot._dof_tree, robot._nb, self.__dict__, DEFAULT_RCOND
            ):
                raise _not_positive_definite()
            return
        # (LAPACK wrappers called with positional arguments: keywords cost ~0.2 µs a call)
        L, info = _potrf(self._a_upper.T, 1, 1)  # lower=1, clean=1
        if info != 0:
            raise _not_positive_definite()
        c, info = _trtrs(L, self.jacobian.T, 1)  # lower=1
        y, info2 = _trtrs(L, c, 1, 1)  # lower=1, trans=1
        if info or info2:  # pragma: no cover - L has a positive diagonal
            raise ModelError("singular Cholesky factor of the joint-space inertia")
        nb = self.robot._nb
        d = c[nb:]
        dtd = d.T @ d
        cache = self.__dict__
        lam_inv = c.T @ c
        cache.update(
            cholesky=L,
            _c_full=c,
            ainv_jt=y,
            _ya=y[nb:],
            actuated_task_map=d,
            _dtd=dtd,
            inverse_task_inertia=lam_inv,
            _jhat_t=L[nb:, nb:] @ d,
        )
        # the factor of Λ⁻¹ (the produced force), as ``_lambda_inv_factor``
        lf, info = _potrf(lam_inv, 1, 1)
        if info == 0:
            rc, _ = _trcon(lf, "1", "L")
            cache["_lambda_inv_factor"] = lf if rc >= DEFAULT_RCOND else None
        else:
            cache["_lambda_inv_factor"] = None
        if d.shape[0] < d.shape[1]:
            cache["_gram"] = (None, 0.0)
            return
        lg, info = _potrf(dtd, 1, 1)
        if info != 0:
            cache["_gram"] = (None, 0.0)
            return
        rc, _ = _trcon(lg, "1", "L")
        cache["_gram"] = (lg, float(rc))

    @cached_property
    def mass_matrix(self) -> np.ndarray:
        """A, joint-space inertia (kg, kg·m, kg·m²), nv × nv, symmetric (from its upper triangle)."""
        a = self._a_upper
        full = np.triu(a)
        full += np.triu(a, 1).T
        return full

    # ---------------------------------------------------------------- factorisations
    @cached_property
    def cholesky(self) -> np.ndarray:
        """L, lower Cholesky factor of A (A = L Lᵀ)."""
        if self._fast and not self._compiled:
            self._core()
            return self.__dict__["cholesky"]
        # the transposed view is Fortran-ordered and holds A's upper triangle as its lower one
        c, info = _potrf(self._a_upper.T, lower=1, clean=1)
        if info != 0:
            raise _not_positive_definite()
        return c

    @cached_property
    def _c_full(self) -> np.ndarray:
        """C = L⁻¹ Jᵀ, nv × m, from the full Cholesky factor (passive coordinates first)."""
        if self._fast and not self._compiled:
            self._core()
            return self.__dict__["_c_full"]
        c, info = _trtrs(self.cholesky, self.jacobian.T, lower=1)
        if info != 0:  # pragma: no cover - L has a positive diagonal
            raise ModelError("singular Cholesky factor of the joint-space inertia")
        return c

    @cached_property
    def _elimination(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
        """Block elimination of the passive coordinates (None for a fixed base).

        With A_bb = L_b L_bᵀ and Z = L_b⁻¹ [A_ba, J_bᵀ] = [Z_a, Z_j]: the Schur complement
        M = A_aa − Z_aᵀ Z_a = A_aa − A_ab A_bb⁻¹ A_ba and Ĵᵀ = J_aᵀ − Z_aᵀ Z_j =
        (J_a − J_b A_bb⁻¹ A_ba)ᵀ, which is (J*)ᵀ when the passive joints form the root (Eq. A.8).
        Returns (L_b, Z_a, Z_j, Ĵᵀ); M is ``actuated_inertia``.

        When the passive coordinates come first (a floating base), all of it is read off one
        Cholesky factor of A: L = [[L_b, 0], [Z_aᵀ, L_M]] and L⁻¹Jᵀ = [Z_j; D].
        """
        robot = self.robot
        if robot.passive_dofs.size == 0:
            return None
        if robot._contiguous:
            nb = robot.passive_dofs.size
            return (self._passive_block_cholesky, self.cholesky[nb:, :nb].T, self._c_full[:nb], self._jhat_t)
        A, J = self.mass_matrix, self.jacobian
        a, b = robot._index_a, robot._index_b
        l_b = self._passive_block_cholesky
        k = robot.num_actuated
        z = linalg.tri_solve(l_b, np.hstack((A[robot._ix_ba], J[:, b].T)), lower=True)
        z_a, z_j = z[:, :k], z[:, k:]
        jhat_t = J[:, a].T - z_a.T @ z_j
        return l_b, z_a, z_j, jhat_t

    @cached_property
    def _jhat_t(self) -> np.ndarray:
        """Ĵᵀ = L_M D = (J_a − J_b A_bb⁻¹ A_ba)ᵀ, k × m (= (J*)ᵀ with the passive joints at the
        root; Jᵀ for a fixed base). M Y_a = Ĵᵀ."""
        if self._fast:
            self._core()
            return self.__dict__["_jhat_t"]
        return self._elimination[3]

    @cached_property
    def actuated_inertia(self) -> np.ndarray:
        """M = Φ⁻¹ = A_aa − A_ab A_bb⁻¹ A_ba, k × k: the inertia the actuators see when the passive
        joints move freely (Schur complement of the passive block)."""
        robot = self.robot
        if robot.passive_dofs.size == 0:
            return self.mass_matrix
        if robot._contiguous:
            lm = self.actuated_inertia_cholesky
            return lm @ lm.T
        z_a = self._elimination[1]
        return self.mass_matrix[robot._ix_aa] - z_a.T @ z_a

    @cached_property
    def actuated_inertia_cholesky(self) -> np.ndarray:
        """L_M, lower Cholesky factor of M = Φ⁻¹ (so R = L_M⁻¹ satisfies RᵀR = Φ)."""
        robot = self.robot
        if robot.passive_dofs.size == 0:
            return self.cholesky
        if robot._contiguous:  # trailing block of the Cholesky factor of A
            nb = robot.passive_dofs.size
            return np.asfortranarray(self.cholesky[nb:, nb:])
        try:
            return linalg.cholesky_lower(self.actuated_inertia)
        except linalg.NotPositiveDefinite as exc:  # pragma: no cover - A is PD, so is M
            raise ModelError("the actuated inertia (Schur complement) is not positive definite") from exc

    @cached_property
    def actuated_task_map(self) -> np.ndarray:
        """D = L_M⁻¹ Ĵᵀ = L_Mᵀ (A⁻¹Jᵀ)_a, k × m: X = Λ Dᵀ R with R = L_M⁻¹, ẍ = Dᵀ R Γ."""
        if self._fast:
            if self._compiled:  # the actuated rows of C = L⁻¹Jᵀ (L = [[L_b, 0], [Z_aᵀ, L_M]])
                return self._c_full[self.robot._nb :]
            self._core()
            return self.__dict__["actuated_task_map"]
        elim = self._elimination
        return linalg.tri_solve(self.actuated_inertia_cholesky, elim[3], lower=True)

    @cached_property
    def _dtd(self) -> np.ndarray:
        if self._fast:
            self._core()
            return self.__dict__["_dtd"]
        d = self.actuated_task_map
        return d.T @ d

    @cached_property
    def _gram(self) -> tuple[np.ndarray | None, float]:
        """(L_G, rcond): Cholesky factor of G = DᵀD (None if it fails) and its rcond estimate."""
        if self._fast:
            self._core()
            return self.__dict__["_gram"]
        d = self.actuated_task_map
        if d.shape[0] < d.shape[1]:
            return None, 0.0
        lg, info = _potrf(self._dtd, lower=1, clean=1)
        if info != 0:
            return None, 0.0
        rc, _ = _trcon(lg, norm="1", uplo="L")
        return lg, float(rc)

    @cached_property
    def ainv_jt(self) -> np.ndarray:
        """Y = A⁻¹ Jᵀ, nv × m (by blocks: Y_a = M⁻¹ Ĵᵀ = L_M⁻ᵀ D, Y_b = L_b⁻ᵀ (Z_j − Z_a Y_a))."""
        if self._fast:
            self._core()
            return self.__dict__["ainv_jt"]
        robot = self.robot
        l_b, z_a, z_j, _ = self._elimination
        y = np.empty((robot.nv, self.task.dim))
        y_a = self._ya
        y[robot._index_a] = y_a
        y[robot._index_b] = linalg.tri_solve(l_b, z_j - z_a @ y_a, lower=True, trans=True)
        return y

    @cached_property
    def _ya(self) -> np.ndarray:
        """Y_a = (A⁻¹ Jᵀ)_a = L_M⁻ᵀ D, k × m: the task acceleration of actuated torques Γ is
        Y_aᵀ Γ, and X = Λ Y_aᵀ."""
        if self._fast:
            self._core()
            return self.__dict__["_ya"]
        return linalg.tri_solve(
            self.actuated_inertia_cholesky, self.actuated_task_map, lower=True, trans=True
        )

    @property
    def gram_cholesky(self) -> tuple[np.ndarray | None, float]:
        """(L_G, rcond): lower Cholesky factor of G = DᵀD (None when it fails) and the reciprocal
        condition estimate of L_G (≈ that of D)."""
        return self._gram

    # ---------------------------------------------------------------- paper's quantities
    @cached_property
    def inverse_task_inertia(self) -> np.ndarray:
        """Λ⁻¹ = J A⁻¹ Jᵀ = DᵀD + Z_jᵀ Z_j, m × m (1/kg for a linear task).

        The split is the one of Eq. 34: DᵀD = J A⁻¹ N_mᵀ Jᵀ and Z_jᵀ Z_j = J_b A_bb⁻¹ J_bᵀ ⪰ 0.
        """
        if self._fast:
            self._core()
            return self.__dict__["inverse_task_inertia"]
        z_j = self._elimination[2]
        return self._dtd + z_j.T @ z_j

    @cached_property
    def _lambda_inv_factor(self) -> np.ndarray | None:
        """Lower Cholesky factor of Λ⁻¹, None when J A⁻¹ Jᵀ is singular or its factor's rcond is
        below DEFAULT_RCOND (Λ does not exist numerically)."""
        c, info = _potrf(self.inverse_task_inertia, 1, 1)  # lower=1, clean=1
        if info != 0:
            return None
        rc, _ = _trcon(c, "1", "L")
        return c if rc >= DEFAULT_RCOND else None

    @cached_property
    def task_inertia(self) -> np.ndarray:
        """Λ = (J A⁻¹ Jᵀ)⁻¹, m × m (kg for a linear task), Eq. 19.

        Raises:
            RankDeficientError: J is rank deficient (a kinematic singularity of the whole robot).
        """
        m = self.task.dim
        factor = self._lambda_inv_factor
        if factor is None:
            # singular values of L⁻¹Jᵀ are the square roots of the eigenvalues of J A⁻¹ Jᵀ
            s = np.sqrt(np.clip(np.linalg.eigvalsh(self.inverse_task_inertia), 0, None))[::-1]
            rank = int((s > 1e-8 * s.max()).sum()) if s.size and s.max() > 0 else 0
            raise RankDeficientError(min(rank, m - 1), m, _cond(s, m), what="J A⁻¹ Jᵀ")
        lam = linalg.cho_solve(factor, np.eye(m))
        return 0.5 * (lam + lam.T)

    @cached_property
    def jbar(self) -> np.ndarray:
        """J̄ = A⁻¹ Jᵀ Λ, nv × m, Eq. 19."""
        return self.ainv_jt @ self.task_inertia

    @cached_property
    def actuated_inverse_inertia(self) -> np.ndarray:
        """Φ = S A⁻¹ Sᵀ, k × k: the inverse inertia seen by the actuators."""
        # Φ = M⁻¹ = Rᵀ R with R = L_M⁻¹ (one triangular inverse and one product: half the
        # work of a Cholesky solve with the identity)
        r, info = _trtri(self.actuated_inertia_cholesky, lower=1)
        if info != 0:  # pragma: no cover - L_M has a positive diagonal
            raise ModelError("singular Cholesky factor of the actuated inertia")
        phi = r.T @ r
        phi += phi.T
        phi *= 0.5
        return phi

    @cached_property
    def torque_to_force(self) -> np.ndarray:
        """X = J̄ᵀ Sᵀ = Λ (A⁻¹Jᵀ)_aᵀ, m × k: end-effector force produced by actuated torques, Eq. 23."""
        return self.task_inertia @ self._ya.T

    def produced_force(self, tau: np.ndarray) -> np.ndarray:
        """F = X Γ (Eq. 23), by a solve with Λ⁻¹; at a singularity of J itself (Λ does not exist)
        the force by the pseudo-inverse, F = (J A⁻¹ Jᵀ)⁺ (A⁻¹Jᵀ)_aᵀ Γ: the least-norm force that
        explains the task acceleration the torques cause."""
        fused = self.__dict__.get("_fused")
        if fused is not None and type(tau) is np.ndarray and tau.dtype == _F64 and tau.shape == (fused.k,):
            f = fused.produced_force(tau)
            if f is not None:
                return f
        factor = self._lambda_inv_factor
        xdd = self._ya.T.dot(tau)  # (the same product as @, bit for bit, and faster)
        if factor is not None:
            f, _ = _potrs(factor, xdd, 1)  # lower=1
            return f
        return np.linalg.pinv(self.inverse_task_inertia, hermitian=True) @ xdd

    @cached_property
    def momentum_projector(self) -> np.ndarray:
        """N_mᵀ = I − J_mᵀ (J_m A⁻¹ J_mᵀ)⁻¹ J_m A⁻¹ with J_m = [A_bb A_ba], nv × nv, Eq. A.5.

        Uses the closed form of Eq. A.7 (J_m A⁻¹ = [I 0], J_m A⁻¹ J_mᵀ = A_bb): the columns of the
        passive coordinates are zero and the actuated rows hold −A_ab A_bb⁻¹.
        """
        b = self.robot.passive_dofs
        A = self.mass_matrix
        n = self.robot.nv
        if b.size == 0:
            return np.eye(n)
        factor = self._passive_block_cholesky
        # N_mᵀ = I − A[:, b] A_bb⁻¹ E_b
        nmt = np.eye(n)
        nmt[:, b] -= A[:, b] @ linalg.cho_solve(factor, np.eye(b.size))
        return nmt

    @cached_property
    def _passive_block_cholesky(self) -> np.ndarray:
        robot = self.robot
        if robot._contiguous:  # leading block of the Cholesky factor of A
            nb = robot.passive_dofs.size
            return np.ascontiguousarray(self.cholesky[:nb, :nb])
        a_bb = self.mass_matrix[robot._ix_bb]
        try:
            return linalg.cholesky_lower(a_bb)
        except linalg.NotPositiveDefinite as exc:
            raise ModelError(
                "the inertia of the passive joints (A_bb) is not positive definite: a passive "
                "joint moves no mass or inertia"
            ) from exc

    @cached_property
    def generalized_jacobian(self) -> np.ndarray:
        """J* = J_a − J_b A_bb⁻¹ A_ba, m × k (Eq. 6 with H = −A_bb⁻¹ A_ba, Eq. A.8).

        H comes from zero generalized momentum of the passive coordinates (Eq. A.3–A.4), which
        is conserved only when the passive joints form the root of the kinematic tree.

        Raises:
            UndefinedMappingError: the passive joints do not form the root of the tree.
        """
        robot = self.robot
        b, a = robot.passive_dofs, robot.actuated_dofs
        J = self.jacobian
        if b.size == 0:
            return J[:, a].copy()
        if not robot.passive_is_root:
            offending = [
                n
                for n in robot.passive_joints
                if robot.model.parents[robot.model.getJointId(n)] != 0
                and robot.model.names[robot.model.parents[robot.model.getJointId(n)]]
                not in robot.passive_joints
            ]
            raise UndefinedMappingError(
                "the generalized Jacobian is defined only when the passive joints form the root of "
                "the kinematic tree (a floating base): it eliminates the passive velocities through "
                "conservation of their momentum (Eq. 4, A.3), which does not hold for passive "
                f"joint(s) {offending} whose parent is an actuated joint. Use ideal_torques, which "
                "is defined for any set of passive joints."
            )
        return self._jhat_t.T.copy()

    # ---------------------------------------------------------------- rank
    def check_rank(self, rcond: float = DEFAULT_RCOND) -> None:
        """Raise RankDeficientError if X = J̄ᵀSᵀ has rank below the task dimension.

        The test is on the reciprocal condition number of D (estimated from the Cholesky factor
        of DᵀD, which has D's singular values); the error reports the rank and condition number
        from an SVD of D.
        """
        lg, rc = self._gram
        if lg is None or rc < rcond:
            m = self.task.dim
            s = self.singular_values
            rank = int((s > rcond * s.max()).sum()) if s.size and s.max() > 0 else 0
            raise RankDeficientError(min(rank, m - 1), m, _cond(s, m))

    @property
    def singular_values(self) -> np.ndarray:
        """Singular values of D (the mass-normalised X), descending."""
        return np.linalg.svd(self.actuated_task_map, compute_uv=False)

    def condition_number(self) -> float:
        """Condition number of X in the mass-normalised form D (inf when rank deficient)."""
        return _cond(self.singular_values, self.task.dim)

    # ---------------------------------------------------------------- velocity terms
    @cached_property
    def actuated_momentum(self) -> np.ndarray:
        """M v_a (k): the actuated inertia times the actuated velocities (zero without ``v``);
        shared by every controller's null-space damping at this state."""
        if self.v is None:
            return np.zeros(self.robot.num_actuated)
        return self.inertia_times(self.v[self.robot._index_a])

    def inertia_times(self, v_a: np.ndarray) -> np.ndarray:
        """M v_a for actuated velocities (or rates) v_a (k), through L_M (M = L_M L_Mᵀ) unless M
        is already formed."""
        m = self.__dict__.get("actuated_inertia")
        if m is not None:
            return m @ v_a
        if self._fast:  # the trailing block of L, as a view (or the compiled product)
            cache = self.__dict__
            if "_gram" not in cache:
                self._core()
            fused = cache.get("_fused")
            if (
                fused is not None
                and type(v_a) is np.ndarray
                and v_a.dtype == _F64
                and v_a.shape == (fused.k,)
            ):
                return fused.inertia_times(v_a)
            nb = self.robot.passive_dofs.size
            lm = self.cholesky[nb:, nb:]
        else:
            lm = self.actuated_inertia_cholesky
        return lm @ (lm.T @ v_a)

    @cached_property
    def nonlinear_effects(self) -> np.ndarray:
        """h(q, v) = C(q, v) v + g(q), nv (N, N·m); zero velocity if ``v`` was not given."""
        v = self.v if self.v is not None else np.zeros(self.robot.nv)
        return pin.nonLinearEffects(self.robot.model, self.robot.data, self.q, v).copy()

    def solve_mass(self, rhs: np.ndarray) -> np.ndarray:
        """A⁻¹ rhs through the Cholesky factor."""
        return linalg.cho_solve(self.cholesky, rhs)


def _not_positive_definite() -> ModelError:
    return ModelError(
        "the joint-space inertia matrix is not positive definite at this configuration: "
        "some joint moves no mass or inertia (give every moving link positive mass and "
        "rotational inertia)"
    )


def _cond(s: np.ndarray, m: int | None = None) -> float:
    if s.size == 0 or s.max() == 0 or (m is not None and s.size < m):
        return float("inf")
    smin = s.min()
    return float(s.max() / smin) if smin > 0 else float("inf")


def compute_task_terms(
    robot: Robot, q: ArrayLike, task: Task | TaskStack | list[Task], v: ArrayLike | None = None
) -> TaskTerms:
    """The dynamics terms of ``robot`` at ``q`` (and ``v``) for ``task``, validated and cached
    (:func:`wbc.dynamics.terms.compute_terms` without contacts).

    ``task`` may be a list of tasks: the terms are those of the stacked Jacobian J = [J₁; J₂; …]
    (:class:`~wbc.model.task_stack.TaskStack`; a list of one task is that task).

    The robot keeps the terms of the last state asked for: calling several mappings at the same
    (q, v, task) computes A, its Cholesky factor and J once.

    Raises:
        InvalidInputError: bad q or v (shape, NaN/inf, non-unit quaternion).
        UnknownFrameError: the task frame is not in the model.
    """
    if type(task) is not Task:
        task = as_task(task)  # a list of tasks: their stack (raises for anything else)
    # fast paths for finite float64 vectors (x·x is finite only when every entry is) of unit
    # quaternions; any doubt goes the full way (which raises with the message)
    if type(q) is np.ndarray and q.dtype == _F64 and q.shape == robot._q_shape and isfinite(q.dot(q)):
        for iq in robot._quaternion_starts:
            x, y, z, w = q[iq : iq + 4].tolist()
            if abs(x * x + y * y + z * z + w * w - 1.0) > 2e-6:
                q = robot.check_configuration(q)  # raises with the message
                break
        else:
            q = q.copy()
    else:
        q = robot.check_configuration(q)
    if v is not None:
        if type(v) is np.ndarray and v.dtype == _F64 and v.shape == robot._v_shape and isfinite(v.dot(v)):
            v = v.copy()
        else:
            v = robot.check_velocity(v)
    key = (q.tobytes(), None if v is None else v.tobytes(), task)
    cache = robot.state_cache
    cached = cache.terms
    if cached is not None and cached[0] == key:
        return cached[1]
    terms = TaskTerms(robot, q, task, v)  # an unknown frame raises before any computation
    cache.store_terms(key, terms)
    return terms


_F64 = np.dtype(np.float64)
_LWA = pin.LOCAL_WORLD_ALIGNED
