# cython: language_level=3, boundscheck=False, wraparound=False, cdivision=True
# cython: initializedcheck=False, nonecheck=False, embedsignature=True
"""Compiled linear algebra of one control step (the compiled core of :mod:`wbc.dynamics.terms`).

For a robot whose passive coordinates come first (a floating base) or that has none (a fixed
base), :func:`core` computes in one call the terms every controller needs (notation of
:mod:`wbc.dynamics.terms`): Y = A⁻¹ Jᵀ, Λ⁻¹ = J Y, Ĵᵀ = J_aᵀ − A_ab A_bb⁻¹ J_bᵀ (= (J*)ᵀ, Eq. A.8),
G = Ĵ Y_a = Dᵀ D, and the Cholesky factors of Λ⁻¹ and G with their condition estimates. A is
factored by the tree-sparse LTL factorization (no fill-in: the work is Σ d(i)² for coordinates of
depth d(i), not nv³/3), so no dense factor of A is formed; the dense factor L and what is read off
it (C = L⁻¹Jᵀ, D, L_M) are left to :mod:`wbc.dynamics.terms`, which computes them on demand (the QP where
limits bind, the contact terms).

The mappings on top of these terms are methods of :class:`FusedCore`: the ideal torques in the
form Γ = Γ₀ + Ĵᵀ G⁻¹ (Λ⁻¹ F − Y_aᵀ Γ₀) (Eq. 24–25), the produced force F = Λ Y_aᵀ Γ (Eq. 23), the
actuated inertia times a velocity (null-space damping), the actuator saturation.

For a robot in contact, :func:`contact_core` computes from the same factor the contact-consistent
terms of ``wbc.dynamics.contact_terms`` (the contact forces' map and bias, the holding torques,
Λ_t, X_c, the rank data) and :class:`ContactCore` the contact ideal torques, the contact forces
and the posture torques: whitened by L⁻ᵀ, the solves of frame-Jacobian rows stay on the chains of
the tree, and the holding and task torques come from a small system in the contact forces (see
:func:`contact_core`). It answers only where no rank decision is near; the QR-based Python code
takes the others.

For the ``qp`` controller, :func:`box_qp` solves a box-constrained QP by an active-set method and
:func:`lexicographic_box` the controller's lexicographic problem at a new state (the working set of
its ε-QP, then the exact optimum on it with the KKT test of ``wbc.control.active_set``); their
source is ``_fused_box.pxi``, included at the end of this file.

For the simulation's RK4 (``wbc.sim.plant``), :func:`dexpinv` is the free-flyer dexp⁻¹ of a stage,
:func:`rk4_stage` a stage's vectors and :func:`rk4_combine` the step's sums (the Python code's
operations in the same order: the same bits).

The pure-Python implementation (``TaskTerms._core`` and friends) spends most of a step in the
per-call cost of ~20 NumPy/LAPACK calls on 3–37-sized matrices; the results agree to rounding
(tests/test_fused.py).

Every function takes arrays that the Python side already validated (float64, the right shapes,
finite where it matters); the checks here only guard memory safety (dtype, dimensions, shapes) and
raise ``ValueError`` when violated: a programming error, not a user input error.
"""

import numpy as np

cimport numpy as cnp
from cpython.mem cimport PyMem_Free, PyMem_Malloc
from libc.math cimport INFINITY, fabs, isfinite, sqrt
from libc.string cimport memcpy

cnp.import_array()

cdef enum:
    MAX_TASK = 6  # a task is rows of a 6-D frame Jacobian
    MAX_ROWS = 96  # largest matrix of the condition estimate (stacked contact rows)


cdef inline cnp.ndarray _fortran(Py_ssize_t rows, Py_ssize_t cols):
    cdef cnp.npy_intp dims[2]
    dims[0] = rows
    dims[1] = cols
    return cnp.PyArray_EMPTY(2, dims, cnp.NPY_DOUBLE, 1)


cdef inline cnp.ndarray _vector(Py_ssize_t n):
    cdef cnp.npy_intp dims[1]
    dims[0] = n
    return cnp.PyArray_EMPTY(1, dims, cnp.NPY_DOUBLE, 0)


cdef inline double* _data(cnp.ndarray a):
    return <double*> cnp.PyArray_DATA(a)


cdef inline int _check_vector(object x, Py_ssize_t n, str what) except -1:
    if type(x) is not np.ndarray or not _native_double(<cnp.ndarray> x) \
            or cnp.PyArray_NDIM(<cnp.ndarray> x) != 1 or cnp.PyArray_DIM(<cnp.ndarray> x, 0) != n:
        raise ValueError(f"{what} must be a float64 vector of size {n} (native byte order, aligned)")
    return 0


cdef inline bint _native_double(cnp.ndarray x) noexcept:
    """float64 in the machine's byte order, aligned: safe to read as C doubles."""
    return cnp.PyArray_TYPE(x) == cnp.NPY_DOUBLE and cnp.PyArray_ISNOTSWAPPED(x) \
        and cnp.PyArray_ISALIGNED(x)


cdef inline double _at(cnp.ndarray x, Py_ssize_t i) noexcept:
    """x[i] of a float64 vector of any stride."""
    return (<double*> (<char*> cnp.PyArray_DATA(x) + i * cnp.PyArray_STRIDE(x, 0)))[0]


cdef double _factor_rcond(const double* src, double* dst, int n, int* ok) noexcept:
    """dst = lower Cholesky factor of the symmetric n × n ``src`` (column-major, strict upper
    zeroed; n ≤ MAX_TASK); ok = 1 on success, 0 when ``src`` is not positive definite. Returns
    the reciprocal 1-norm condition estimate of the factor by LAPACK's algorithm (:func:`_trcon`),
    as the pure-Python path's ``dtrcon``: both paths make the same rank decisions."""
    if _dense_cholesky(src, n, dst, n):
        ok[0] = 0
        return 0.0
    ok[0] = 1
    return _trcon(dst, n)


cdef void _tri_solve(const double* L, int n, double* x, bint trans) noexcept:
    """x ← L⁻¹ x (or L⁻ᵀ x) for the lower column-major n × n L."""
    cdef int i, p
    cdef double s
    if not trans:
        for i in range(n):
            s = x[i]
            for p in range(i):
                s -= L[i + p * n] * x[p]
            x[i] = s / L[i + i * n]
    else:
        for i in range(n - 1, -1, -1):
            s = x[i]
            for p in range(i + 1, n):
                s -= L[p + i * n] * x[p]
            x[i] = s / L[i + i * n]


cdef inline double _asum(const double* x, int n) noexcept:
    cdef double s = 0.0
    cdef int i
    for i in range(n):
        s += fabs(x[i])
    return s


cdef inline int _iamax(const double* x, int n) noexcept:
    cdef int i, j = 0
    cdef double m = fabs(x[0])
    for i in range(1, n):
        if fabs(x[i]) > m:
            m, j = fabs(x[i]), i
    return j


cdef double _trcon(const double* L, int n) noexcept:
    """LAPACK's ``dtrcon('1', 'L', 'N')`` for a small lower triangular L (column-major n × n,
    n ≤ MAX_ROWS):
    1 / (‖L‖₁ · est), with est Hager's and Higham's estimate of ‖L⁻¹‖₁ (``dlacn2``, at most 5
    iterations) and the triangular solves of ``dlatrs`` without its overflow scaling (which never
    applies to the factors here: their entries are far from the overflow threshold)."""
    cdef double x[MAX_ROWS]
    cdef int isgn[MAX_ROWS]
    cdef double anorm = 0.0, est, estold, temp, s, altsgn
    cdef int i, j, jlast, it, converged
    for j in range(n):
        anorm = max(anorm, _asum(L + j + j * n, n - j))
    if not anorm > 0.0:
        return 0.0
    for i in range(n):
        x[i] = 1.0 / n
    _tri_solve(L, n, x, False)
    if n == 1:
        est = fabs(x[0])
    else:
        est = _asum(x, n)
        for i in range(n):
            x[i] = 1.0 if x[i] >= 0.0 else -1.0
            isgn[i] = <int> x[i]
        _tri_solve(L, n, x, True)
        j = _iamax(x, n)
        it = 2
        while True:
            for i in range(n):
                x[i] = 0.0
            x[j] = 1.0
            _tri_solve(L, n, x, False)
            estold = est
            est = _asum(x, n)
            converged = 1
            for i in range(n):
                if (1 if x[i] >= 0.0 else -1) != isgn[i]:
                    converged = 0
                    break
            if converged or est <= estold:  # a repeated sign vector, or cycling
                break
            for i in range(n):
                x[i] = 1.0 if x[i] >= 0.0 else -1.0
                isgn[i] = <int> x[i]
            _tri_solve(L, n, x, True)
            jlast = j
            j = _iamax(x, n)
            if x[jlast] != fabs(x[j]) and it < 5:
                it += 1
                continue
            break
        altsgn = 1.0
        for i in range(n):
            x[i] = altsgn * (1.0 + <double> i / (n - 1))
            altsgn = -altsgn
        _tri_solve(L, n, x, False)
        temp = 2.0 * (_asum(x, n) / (3 * n))
        if temp > est:
            est = temp
    if est == 0.0 or not isfinite(est):
        return 0.0
    return (1.0 / anorm) / est


def trcon(L):
    """The rcond estimate of :func:`_trcon` for a lower triangular float64 matrix of size ≤ 96
    (for tests against LAPACK's ``dtrcon``)."""
    a = np.asfortranarray(L, dtype=np.float64)
    if a.ndim != 2 or a.shape[0] != a.shape[1] or not 1 <= a.shape[0] <= MAX_ROWS:
        raise ValueError("L must be a square matrix of size 1..96")
    return _trcon(_data(a), a.shape[0])


cdef class Limits:
    """Actuator limits for :meth:`FusedCore.finish`: ``lower``/``upper`` (k; N or N·m) clip the
    torques, ``lower_hit``/``upper_hit`` are the thresholds at which a limit counts as hit
    (±inf for infinite limits)."""

    cdef readonly cnp.ndarray lower, upper, lower_hit, upper_hit
    cdef double* lo
    cdef double* up
    cdef double* lo_hit
    cdef double* up_hit
    cdef readonly Py_ssize_t size

    def __init__(self, lower, upper, lower_hit, upper_hit):
        arrays = [np.array(x, dtype=np.float64, copy=True, order="C")
                  for x in (lower, upper, lower_hit, upper_hit)]
        n = arrays[0].shape[0]
        for a in arrays:
            if a.ndim != 1 or a.shape[0] != n:
                raise ValueError("limits must be four float64 vectors of one size")
        self.lower, self.upper, self.lower_hit, self.upper_hit = arrays
        self.lo, self.up = _data(self.lower), _data(self.upper)
        self.lo_hit, self.up_hit = _data(self.lower_hit), _data(self.upper_hit)
        self.size = n
        for a in arrays:
            a.flags.writeable = False

    def __reduce__(self):
        return Limits, (self.lower, self.upper, self.lower_hit, self.upper_hit)


cdef class FusedCore:
    """The factors of one state (see the module doc); built by :func:`core`.

    Its arrays are the ones stored in the terms' cache (``ainv_jt``, ``_dtd``,
    ``inverse_task_inertia``, ``_jhat_t``, the factors of Λ⁻¹ and G); it also owns a buffer with
    the compact pattern of A, the passive rows of A and their Cholesky factor (for
    :meth:`inertia_times`). Nothing is written after :func:`core` returns.
    """

    cdef readonly int nv, m, nb, k
    cdef readonly bint has_gram, has_lambda
    cdef readonly cnp.ndarray ainv_jt, dtd, lam_inv, jhat_t, lam_factor, gram_factor
    cdef bint ready  # set by core() once every buffer is filled
    cdef double* buffer  # owned: the pattern of A, the passive rows of A and their factor
    cdef double* W
    cdef readonly Tree tree
    cdef double* Y
    cdef double* LI
    cdef double* JH
    cdef double* LF
    cdef double* LG
    cdef double* LB
    cdef double* AB
    cdef double* FT  # the tree-sparse factor L of A = Lᵀ L (compact segments, as W)
    cdef double* JP  # L⁻ᵀ Jᵀ (row-major nv × m)

    def __init__(self):
        raise TypeError("a FusedCore is built by wbc._fused.core()")

    def __dealloc__(self):
        PyMem_Free(self.buffer)

    cdef int _ready(self) except -1:
        if not self.ready:
            raise ValueError("this FusedCore was not built by core()")
        return 0

    def ideal(self, force, tau0=None):
        """Γ = Γ₀ + Ĵᵀ G⁻¹ (Λ⁻¹ F − Y_aᵀ Γ₀) (Eq. 24–25 with the acceleration-energy weight; the
        form of ``wbc.control.mappings.ideal_from_gram``): k-vector, N or N·m.

        Args:
            force: desired force F (m; N or N·m), float64.
            tau0: secondary torque Γ₀ (k) or None (zero).

        Raises:
            ValueError: G has no Cholesky factor (X rank deficient: the caller checks first), or
                bad shapes.
        """
        self._ready()
        if not self.has_gram:
            raise ValueError("X is rank deficient: no exact ideal torques")
        _check_vector(force, self.m, "force")
        cdef bint with_tau0 = tau0 is not None
        if with_tau0:
            _check_vector(tau0, self.k, "tau0")
        cdef int m = self.m, k = self.k, nv = self.nv, nb = self.nb, i, j, info = 0, one = 1
        cdef double xdd[MAX_TASK]
        cdef double s
        cdef char lo = b'L'
        cdef cnp.ndarray f = <cnp.ndarray> force
        for i in range(m):
            s = 0.0
            for j in range(m):
                s += self.LI[i + j * m] * _at(f, j)
            xdd[i] = s
        cdef cnp.ndarray t0
        cdef const double* ya = self.Y + nb
        if with_tau0:
            t0 = <cnp.ndarray> tau0
            for i in range(m):
                s = 0.0
                for j in range(k):
                    s += ya[j + i * nv] * _at(t0, j)
                xdd[i] -= s
        _cho_solve(self.LG, m, xdd)
        cdef cnp.ndarray tau = _vector(k)
        cdef double* out = _data(tau)
        for j in range(k):
            s = 0.0
            for i in range(m):
                s += self.JH[j + i * k] * xdd[i]
            out[j] = s
        if with_tau0:
            for j in range(k):
                out[j] += _at(t0, j)
        return tau

    cdef void _task_acceleration(self, cnp.ndarray tau, double* out) noexcept:
        cdef int i, j, nv = self.nv, k = self.k
        cdef const double* ya = self.Y + self.nb
        cdef double s
        for i in range(self.m):
            s = 0.0
            for j in range(k):
                s += ya[j + i * nv] * _at(tau, j)
            out[i] = s

    def produced_force(self, tau):
        """F = X Γ = Λ Y_aᵀ Γ (Eq. 23), by a solve with the factor of Λ⁻¹; None when Λ⁻¹ has no
        well-conditioned factor (the caller uses the pseudo-inverse)."""
        self._ready()
        _check_vector(tau, self.k, "tau")
        if not self.has_lambda:
            return None
        cdef cnp.ndarray out = _vector(self.m)
        self._force(<cnp.ndarray> tau, _data(out))
        return out

    cdef void _force(self, cnp.ndarray tau, double* out) noexcept:
        cdef int m = self.m, one = 1, info = 0
        cdef char lo = b'L'
        self._task_acceleration(tau, out)
        _cho_solve(self.LF, m, out)

    def inertia_times(self, v_a):
        """M v_a (k): the actuated inertia M = Φ⁻¹ = A_aa − A_ab A_bb⁻¹ A_ba times actuated
        velocities (or rates) v_a (k), as w = A [0; v_a] (the sparse product) and
        M v_a = w_a − A_ab A_bb⁻¹ w_b."""
        self._ready()
        _check_vector(v_a, self.k, "v_a")
        cdef int k = self.k, nv = self.nv, i
        cdef cnp.ndarray vv = <cnp.ndarray> v_a
        cdef double* w = <double*> PyMem_Malloc(3 * nv * sizeof(double))
        if w == NULL:
            raise MemoryError()
        cdef cnp.ndarray out = _vector(k)
        try:
            for i in range(k):
                w[i] = _at(vv, i)
            self._inertia_times(w, _data(out), w + nv)
        finally:
            PyMem_Free(w)
        return out

    cdef void _inertia_times(self, const double* v_a, double* out, double* work) noexcept:
        """out = M v_a (k; ``work``: 2 nv doubles)."""
        cdef int k = self.k, nv = self.nv, nb = self.nb, i, j, c, u
        cdef const double* W = self.W
        cdef const cnp.npy_intp* off = self.tree.off
        cdef const cnp.npy_intp* anc = self.tree.anc
        cdef double* w = work
        cdef double* x = work + nv
        cdef const double* sc
        cdef double s, xc
        for i in range(nv):
            x[i] = 0.0 if i < nb else v_a[i - nb]
            w[i] = 0.0
        for c in range(nv):
            sc = W + off[c]
            xc = x[c]
            s = sc[0] * xc
            for u in range(1, off[c + 1] - off[c]):
                j = <int> anc[off[c] + u]
                s += sc[u] * x[j]
                w[j] += sc[u] * xc
            w[c] += s
        if nb:
            _cho_solve(self.LB, nb, w)  # w_b ← A_bb⁻¹ w_b
        for i in range(k):
            s = w[nb + i]
            for j in range(nb):  # A_ab[i, j] = A[j, nb + i]
                s -= self.AB[j + (nb + i) * nb] * w[j]
            out[i] = s

    def finish(self, tau, Limits limits not None, bint saturate=True):
        """(applied, force, hit): the torques after saturation (a new array), the force they
        produce (Eq. 23; None without a factor of Λ⁻¹) and the indices (intp) of the limits hit.

        With ``saturate=False`` the caller knows ``tau`` is strictly within the limits: applied
        is a copy of ``tau`` and no limit is hit.
        """
        self._ready()
        _check_vector(tau, self.k, "tau")
        if limits.size != self.k:
            raise ValueError("limits are not of the actuated size")
        cdef int k = self.k, j, nhit = 0
        cdef double x
        cdef cnp.ndarray t = <cnp.ndarray> tau
        cdef cnp.ndarray applied = _vector(k)
        cdef double* ap = _data(applied)
        cdef cnp.npy_intp dims[1]
        cdef cnp.ndarray hit
        cdef cnp.npy_intp* hp
        for j in range(k):
            ap[j] = _at(t, j)
        if saturate:
            for j in range(k):
                x = ap[j]
                if x >= limits.up_hit[j] or x <= limits.lo_hit[j]:
                    nhit += 1
        dims[0] = nhit
        hit = cnp.PyArray_EMPTY(1, dims, cnp.NPY_INTP, 0)
        if nhit:
            hp = <cnp.npy_intp*> cnp.PyArray_DATA(hit)
            nhit = 0
            for j in range(k):
                x = ap[j]
                if x >= limits.up_hit[j] or x <= limits.lo_hit[j]:
                    hp[nhit] = j
                    nhit += 1
                    # np.minimum(np.maximum(tau, lower), upper)
                    if x < limits.lo[j]:
                        x = limits.lo[j]
                    if x > limits.up[j]:
                        x = limits.up[j]
                    ap[j] = x
        if not self.has_lambda:
            return applied, None, hit
        cdef cnp.ndarray force = _vector(self.m)
        self._force(applied, _data(force))
        return applied, force, hit

    def within(self, tau, Limits limits not None):
        """True when every torque is strictly inside (lower_hit, upper_hit) and τ·τ is finite."""
        self._ready()
        _check_vector(tau, self.k, "tau")
        if limits.size != self.k:
            raise ValueError("limits are not of the actuated size")
        cdef int j
        cdef double x, ss = 0.0
        cdef cnp.ndarray t = <cnp.ndarray> tau
        for j in range(self.k):
            x = _at(t, j)
            if not (x < limits.up_hit[j] and x > limits.lo_hit[j]):
                return False
            ss += x * x
        return isfinite(ss)  # (as the pure path's test of τ·τ)


cdef class Tree:
    """The branch-induced sparsity of a robot's joint-space inertia A, built once per robot.

    Coordinate c has the ancestors a_c = (λ(c), λ(λ(c)), …) (``parents`` = λ, Pinocchio's
    ``data.parents_fromRow``). Row c of the factor L (A = Lᵀ L) is stored compactly as one segment
    [L_cc, L_{c,a_c[0]}, L_{c,a_c[1]}, …] of length 1 + d(c); the segment of an ancestor i = a_c[t]
    is [L_ii, L_{i,a_c[t+1]}, …], which lines up with the tail of c's segment, so the updates of
    the factorization are contiguous (Featherstone, *Rigid Body Dynamics Algorithms*, §6.5).
    """

    cdef readonly int nv, size
    cdef cnp.ndarray _parents
    cdef cnp.npy_intp* off  # owned: offsets of the segments (nv + 1)
    cdef cnp.npy_intp* anc  # owned: the coordinate of each segment entry (size)

    def __init__(self, parents):
        if self.off != NULL:
            raise TypeError("a Tree is immutable: build a new one")
        par = np.array(parents, dtype=np.intp, copy=True)
        if par.ndim != 1 or par.shape[0] < 1:
            raise ValueError("parents must be a non-empty vector")
        n = par.shape[0]
        for i in range(n):
            if not -1 <= par[i] < i:
                raise ValueError("parents: every coordinate's parent must come before it (or be -1)")
        lists = []
        for c in range(n):
            chain, i = [c], par[c]
            while i >= 0:
                chain.append(i)
                i = par[i]
            lists.append(chain)
        size = sum(len(x) for x in lists)
        self.off = <cnp.npy_intp*> PyMem_Malloc((n + 1) * sizeof(cnp.npy_intp))
        self.anc = <cnp.npy_intp*> PyMem_Malloc(size * sizeof(cnp.npy_intp))
        if self.off == NULL or self.anc == NULL:
            raise MemoryError()
        cdef Py_ssize_t pos = 0
        for c, chain in enumerate(lists):
            self.off[c] = pos
            for i in chain:  # entry 0 of a segment: c itself, then its ancestors
                self.anc[pos] = i
                pos += 1
        self.off[n] = pos
        self.nv, self.size = n, size
        par.flags.writeable = False
        self._parents = par

    def __dealloc__(self):
        PyMem_Free(self.off)
        PyMem_Free(self.anc)

    def __reduce__(self):
        return Tree, (self._parents,)

    @property
    def parents(self):
        """Parent coordinate of each coordinate (−1 at a root), read-only."""
        return self._parents

    @property
    def offsets(self):
        """Start of each coordinate's segment (nv + 1 entries; a copy)."""
        return np.array([self.off[i] for i in range(self.nv + 1)], dtype=np.intp)

    @property
    def ancestors(self):
        """Each segment's coordinates: the coordinate, then its ancestors root-wards (a copy)."""
        return np.array([self.anc[i] for i in range(self.size)], dtype=np.intp)


def core(a_upper, jacobian, Tree tree not None, int nb, dict cache not None, double lambda_rcond):
    """Factor one state and fill ``cache`` (a TaskTerms ``__dict__``) with ``ainv_jt`` (Y),
    ``_ya``, ``_jhat_t`` (Ĵᵀ), ``_dtd`` (G), ``inverse_task_inertia`` (Λ⁻¹),
    ``_lambda_inv_factor`` (None when Λ⁻¹ is not positive definite or its factor's rcond is below
    ``lambda_rcond``), ``_gram`` = (L_G or None, rcond) and ``_fused`` (the :class:`FusedCore`).

    A is factored as A = Lᵀ L by the tree-sparse (branch-induced sparsity) factorization of
    Featherstone (*Rigid Body Dynamics Algorithms*, 2008, §6.5): with the coordinates numbered so
    that every parent comes before its children, L has the sparsity of A (no fill-in), and the
    work is Σ d(i)² for d(i) the depth of coordinate i, instead of nv³/3. Then

    * Y = A⁻¹ Jᵀ = L⁻¹ L⁻ᵀ Jᵀ (two sparse triangular solves), Λ⁻¹ = J Y;
    * Ĵᵀ = J_aᵀ − A_ab A_bb⁻¹ J_bᵀ (= (J*)ᵀ, Eq. A.8), with a dense Cholesky factor of the passive
      block A_bb (nb × nb);
    * G = Ĵ Y_a = Y_aᵀ M Y_a = Dᵀ D (M Y_a = Ĵᵀ), symmetrised.

    Args:
        a_upper: A (nv × nv, float64); only the entries (i, j), i an ancestor of j or i = j, of
            its upper triangle are read (the entries Pinocchio's CRBA writes).
        jacobian: J (m × nv, float64, 1 ≤ m ≤ 6).
        tree: the sparsity of A (:class:`Tree` of the robot's ``parents_fromRow``).
        nb: number of passive coordinates (the first nb; 0 for a fixed base).
        cache: the dict to fill.
        lambda_rcond: rcond of the factor of Λ⁻¹ below which Λ counts as not existing.

    Returns:
        info: 0, or 1 + the coordinate at which A (or A_bb) is not positive definite (nothing is
        stored then).
    """
    if type(a_upper) is not np.ndarray or type(jacobian) is not np.ndarray:
        raise ValueError("a_upper and jacobian must be NumPy arrays")
    cdef cnp.ndarray A = <cnp.ndarray> a_upper
    cdef cnp.ndarray J = <cnp.ndarray> jacobian
    if not _native_double(A) or not _native_double(J) or cnp.PyArray_NDIM(A) != 2 \
            or cnp.PyArray_NDIM(J) != 2:
        raise ValueError("a_upper and jacobian must be 2-D float64 arrays (native byte order, aligned)")
    cdef int nv = <int> cnp.PyArray_DIM(A, 0)
    cdef int m = <int> cnp.PyArray_DIM(J, 0)
    if cnp.PyArray_DIM(A, 1) != nv or cnp.PyArray_DIM(J, 1) != nv or not 1 <= m <= MAX_TASK \
            or not 0 <= nb < nv or tree.nv != nv:
        raise ValueError("shapes: a_upper nv × nv, jacobian m × nv with 1 ≤ m ≤ 6, 0 ≤ nb < nv, "
                         "a tree of nv coordinates")
    cdef const cnp.npy_intp* off = tree.off
    cdef const cnp.npy_intp* anc = tree.anc
    cdef int i, j, c, r, t, u, dep
    cdef double* y
    cdef double* z
    cdef double* sc
    cdef double* si
    cdef const cnp.npy_intp* ac
    cdef int k = nv - nb, info = 0, ok = 0
    cdef Py_ssize_t as0 = cnp.PyArray_STRIDE(A, 0), as1 = cnp.PyArray_STRIDE(A, 1)
    cdef Py_ssize_t js0 = cnp.PyArray_STRIDE(J, 0), js1 = cnp.PyArray_STRIDE(J, 1)
    cdef char* ap = <char*> cnp.PyArray_DATA(A)
    cdef char* jp = <char*> cnp.PyArray_DATA(J)
    cdef double s, d, rc_l = 0.0, rc_g = 0.0

    cdef FusedCore fc = FusedCore.__new__(FusedCore)
    fc.nv, fc.m, fc.nb, fc.k = nv, m, nb, k
    fc.tree = tree
    # the pattern entries of A in compact segments (as L's; see Tree), kept for inertia_times
    cdef cnp.npy_intp dims[1]
    dims[0] = tree.size
    fc.buffer = <double*> PyMem_Malloc((2 * tree.size + nb * nv + nb * nb + nv * m) * sizeof(double))
    if fc.buffer == NULL:
        raise MemoryError()
    cdef double* W = fc.buffer
    fc.W = W
    fc.AB = W + tree.size
    fc.LB = fc.AB + nb * nv
    fc.FT = fc.LB + nb * nb
    fc.JP = fc.FT + tree.size
    for c in range(nv):
        sc = W + off[c]
        sc[0] = (<double*> (ap + c * as0 + c * as1))[0]
        for u in range(1, off[c + 1] - off[c]):
            sc[u] = (<double*> (ap + anc[off[c] + u] * as0 + c * as1))[0]  # A[a, c], a < c
    cdef double* F = fc.FT
    cdef double* T = <double*> PyMem_Malloc(nv * m * sizeof(double))
    if T == NULL:
        raise MemoryError()
    # T: Jᵀ, then Y, row-major nv × m (the m columns at once)
    cdef double inv, l
    cdef double sv[MAX_TASK]
    try:
        memcpy(F, W, tree.size * sizeof(double))
        for c in range(nv - 1, -1, -1):  # the LTL factorization, leaves first
            sc = F + off[c]
            ac = anc + off[c]
            dep = <int> (off[c + 1] - off[c]) - 1
            d = sc[0]
            if not d > 0.0:
                return c + 1
            d = sqrt(d)
            sc[0] = d
            inv = 1.0 / d
            for u in range(1, dep + 1):
                sc[u] *= inv
            for t in range(1, dep + 1):  # i = a_c[t−1]: row i −= L_ci · (tail of row c)
                si = F + off[ac[t]]
                s = sc[t]
                for u in range(t, dep + 1):
                    si[u - t] -= s * sc[u]

        # Y = A⁻¹ Jᵀ = L⁻¹ (L⁻ᵀ Jᵀ)
        for i in range(nv):
            for r in range(m):
                T[i * m + r] = (<double*> (jp + r * js0 + i * js1))[0]
        for c in range(nv - 1, -1, -1):  # Lᵀ z = b: descendants first
            sc = F + off[c]
            ac = anc + off[c]
            inv = 1.0 / sc[0]
            for r in range(m):
                sv[r] = T[c * m + r] * inv
                T[c * m + r] = sv[r]
            for u in range(1, off[c + 1] - off[c]):
                y = T + ac[u] * m
                l = sc[u]
                for r in range(m):
                    y[r] -= l * sv[r]
        memcpy(fc.JP, T, nv * m * sizeof(double))  # L⁻ᵀ Jᵀ, kept for the contact core
        for c in range(nv):  # L x = z: ancestors first
            sc = F + off[c]
            ac = anc + off[c]
            for r in range(m):
                sv[r] = T[c * m + r]
            for u in range(1, off[c + 1] - off[c]):
                y = T + ac[u] * m
                l = sc[u]
                for r in range(m):
                    sv[r] -= l * y[r]
            inv = 1.0 / sc[0]
            for r in range(m):
                T[c * m + r] = sv[r] * inv
        fc.ainv_jt = _fortran(nv, m)
        fc.Y = _data(fc.ainv_jt)
        for i in range(nv):
            for r in range(m):
                fc.Y[i + r * nv] = T[i * m + r]
    finally:
        PyMem_Free(T)

    # Λ⁻¹ = J Y (symmetrised)
    fc.lam_inv = _fortran(m, m)
    fc.LI = _data(fc.lam_inv)
    for r in range(m):
        for c in range(r + 1):
            s = 0.0
            for i in range(nv):
                s += (<double*> (jp + r * js0 + i * js1))[0] * fc.Y[i + c * nv]
            fc.LI[r + c * m] = s
    for r in range(m):
        for c in range(r):
            s = 0.0
            for i in range(nv):
                s += (<double*> (jp + c * js0 + i * js1))[0] * fc.Y[i + r * nv]
            s = 0.5 * (fc.LI[r + c * m] + s)
            fc.LI[r + c * m] = s
            fc.LI[c + r * m] = s

    # L_bb (dense Cholesky of the passive block, lower, column-major nb × nb) and Ĵᵀ
    fc.jhat_t = _fortran(k, m)
    fc.JH = _data(fc.jhat_t)
    for r in range(m):
        for i in range(k):
            fc.JH[i + r * k] = (<double*> (jp + r * js0 + (nb + i) * js1))[0]
    if nb:
        # the passive rows of A, dense (nb × nv, column-major): A_bb and A_ba = A_abᵀ
        _passive_rows(W, off, anc, nv, nb, fc.AB)
        info = _dense_cholesky(fc.AB, nb, fc.LB, nb)
        if info:
            return info
        z = <double*> PyMem_Malloc(nb * sizeof(double))
        if z == NULL:
            raise MemoryError()
        try:
            for r in range(m):  # Ĵᵀ[:, r] = J_aᵀ[:, r] − A_ab A_bb⁻¹ J_bᵀ[:, r]
                for i in range(nb):
                    z[i] = (<double*> (jp + r * js0 + i * js1))[0]
                _cho_solve(fc.LB, nb, z)
                for i in range(k):
                    s = 0.0
                    for j in range(nb):  # A_ab[i, j] = A[j, nb + i]
                        s += fc.AB[j + (nb + i) * nb] * z[j]
                    fc.JH[i + r * k] -= s
        finally:
            PyMem_Free(z)

    # G = Ĵ Y_a (symmetrised: G = Y_aᵀ M Y_a exactly)
    fc.dtd = _fortran(m, m)
    cdef double* G = _data(fc.dtd)
    for r in range(m):
        for c in range(r + 1):
            s = 0.0
            d = 0.0
            for i in range(k):
                s += fc.JH[i + r * k] * fc.Y[nb + i + c * nv]
                d += fc.JH[i + c * k] * fc.Y[nb + i + r * nv]
            s = 0.5 * (s + d)
            G[r + c * m] = s
            G[c + r * m] = s

    # the factors of Λ⁻¹ and of G, with their rcond estimates
    fc.lam_factor = _fortran(m, m)
    rc_l = _factor_rcond(fc.LI, _data(fc.lam_factor), m, &ok)
    fc.has_lambda = ok and rc_l >= lambda_rcond
    fc.LF = _data(fc.lam_factor)
    if k >= m:
        fc.gram_factor = _fortran(m, m)
        rc_g = _factor_rcond(G, _data(fc.gram_factor), m, &ok)
        fc.has_gram = ok
    else:
        fc.has_gram = False
    fc.LG = _data(fc.gram_factor) if fc.has_gram else NULL

    cache["ainv_jt"] = fc.ainv_jt
    cache["_ya"] = fc.ainv_jt[nb:]
    cache["_dtd"] = fc.dtd
    cache["inverse_task_inertia"] = fc.lam_inv
    cache["_jhat_t"] = fc.jhat_t
    cache["_lambda_inv_factor"] = fc.lam_factor if fc.has_lambda else None
    cache["_gram"] = (fc.gram_factor, rc_g) if fc.has_gram else (None, 0.0)
    cache["_fused"] = fc
    fc.ready = True
    return 0


cdef void _passive_rows(const double* W, const cnp.npy_intp* off, const cnp.npy_intp* anc, int nv,
                        int nb, double* AB) noexcept:
    """AB (column-major nb × nv) = the first nb rows of A, from its compact pattern W (zero where
    neither coordinate is an ancestor of the other)."""
    cdef int c, u, a
    for c in range(nb * nv):
        AB[c] = 0.0
    for c in range(nv):
        if c < nb:
            AB[c + c * nb] = W[off[c]]
        for u in range(1, off[c + 1] - off[c]):
            a = <int> anc[off[c] + u]  # a < c: A[a, c] = A[c, a]
            if a < nb:
                AB[a + c * nb] = W[off[c] + u]
                if c < nb:
                    AB[c + a * nb] = W[off[c] + u]


cdef int _dense_cholesky(const double* W, int ldw, double* L, int n) noexcept:
    """L (column-major n × n, lower, strict upper zeroed) = Cholesky factor of the leading n × n
    block of the symmetric matrix whose lower triangle is in W (leading dimension ldw).
    Returns 0, or 1 + the column where the block is not positive definite."""
    cdef int i, j, p
    cdef double s, d
    for j in range(n):
        for i in range(j):
            L[i + j * n] = 0.0
        s = W[j + j * ldw]
        for p in range(j):
            s -= L[j + p * n] * L[j + p * n]
        if not s > 0.0:
            return j + 1
        s = sqrt(s)
        L[j + j * n] = s
        for i in range(j + 1, n):
            d = W[i + j * ldw]
            for p in range(j):
                d -= L[i + p * n] * L[j + p * n]
            L[i + j * n] = d / s
    return 0


cdef void _cho_solve(const double* L, int n, double* x) noexcept:
    """x ← (L Lᵀ)⁻¹ x for the lower column-major n × n factor L."""
    cdef int i, p
    cdef double s
    for i in range(n):
        s = x[i]
        for p in range(i):
            s -= L[i + p * n] * x[p]
        x[i] = s / L[i + i * n]
    for i in range(n - 1, -1, -1):
        s = x[i]
        for p in range(i + 1, n):
            s -= L[p + i * n] * x[p]
        x[i] = s / L[i + i * n]


# ------------------------------------------------------------------------------ robots in contact


cdef void _fwd_cols(const double* F, const cnp.npy_intp* off, const cnp.npy_intp* anc, int nv,
                    double* T, int p) noexcept:
    """T ← L⁻ᵀ T (Lᵀ z = b, descendants first) for the tree-sparse factor A = Lᵀ L (compact
    segments of :class:`Tree`); T row-major nv × p."""
    cdef int c, r, u
    cdef double inv, l
    cdef double* y
    cdef double* t
    cdef const double* sc
    cdef const cnp.npy_intp* ac
    for c in range(nv - 1, -1, -1):
        sc = F + off[c]
        ac = anc + off[c]
        t = T + c * p
        inv = 1.0 / sc[0]
        for r in range(p):
            t[r] *= inv
        for u in range(1, off[c + 1] - off[c]):
            y = T + ac[u] * p
            l = sc[u]
            for r in range(p):
                y[r] -= l * t[r]


cdef void _back_cols(const double* F, const cnp.npy_intp* off, const cnp.npy_intp* anc, int nv,
                     double* T, int p) noexcept:
    """T ← L⁻¹ T (L x = z, ancestors first); T row-major nv × p."""
    cdef int c, r, u
    cdef double inv, l
    cdef double* y
    cdef double* t
    cdef const double* sc
    cdef const cnp.npy_intp* ac
    for c in range(nv):
        sc = F + off[c]
        ac = anc + off[c]
        t = T + c * p
        for u in range(1, off[c + 1] - off[c]):
            y = T + ac[u] * p
            l = sc[u]
            for r in range(p):
                t[r] -= l * y[r]
        inv = 1.0 / sc[0]
        for r in range(p):
            t[r] *= inv


cdef void _fwd_chain(const double* F, const cnp.npy_intp* off, const cnp.npy_intp* anc, double* t,
                     int c0) noexcept:
    """t ← L⁻ᵀ t for a vector t (nv) that is zero outside the chain of c0 (c0 and its ancestors,
    the coordinates of segment c0): the result is too, and only the chain is visited (the work
    is depth², not the size of the tree)."""
    cdef int u, v, c
    cdef double x
    cdef const double* sc
    for u in range(off[c0], off[c0 + 1]):  # c0, then its ancestors root-wards
        c = <int> anc[u]
        sc = F + off[c]
        x = t[c] / sc[0]
        t[c] = x
        for v in range(1, off[c + 1] - off[c]):
            t[anc[off[c] + v]] -= sc[v] * x


cdef double _chain_dot(const cnp.npy_intp* off, const cnp.npy_intp* anc, int c0, int nv,
                       const double* a, const double* b) noexcept:
    """aᵀ b for a zero outside the chain of c0 (c0 < 0: a dense)."""
    cdef int u, i
    cdef double s = 0.0
    if c0 < 0:
        for i in range(nv):
            s += a[i] * b[i]
        return s
    for u in range(off[c0], off[c0 + 1]):
        i = <int> anc[u]
        s += a[i] * b[i]
    return s


cdef void _singular_values(const double* a, int n, double* s) noexcept:
    """Singular values (descending) of the column-major n × n matrix ``a`` (n ≤ MAX_TASK) by
    one-sided Jacobi rotations (Hestenes): the columns are orthogonalised until every pair is
    orthogonal to 1e-15 relative, the singular values are then the column norms (to high relative
    accuracy, also the small ones)."""
    cdef double w[MAX_TASK * MAX_TASK]
    cdef int i, j, p, sweep, rotated
    cdef double alpha, beta, gamma, zeta, t, c, sn, x, y
    for i in range(n * n):
        w[i] = a[i]
    for sweep in range(60):
        rotated = 0
        for i in range(n - 1):
            for j in range(i + 1, n):
                alpha = beta = gamma = 0.0
                for p in range(n):
                    alpha += w[p + i * n] * w[p + i * n]
                    beta += w[p + j * n] * w[p + j * n]
                    gamma += w[p + i * n] * w[p + j * n]
                if gamma == 0.0 or fabs(gamma) <= 1e-15 * sqrt(alpha * beta):
                    continue
                rotated = 1
                zeta = (beta - alpha) / (2.0 * gamma)
                t = (1.0 if zeta >= 0.0 else -1.0) / (fabs(zeta) + sqrt(1.0 + zeta * zeta))
                c = 1.0 / sqrt(1.0 + t * t)
                sn = c * t
                for p in range(n):
                    x = w[p + i * n]
                    y = w[p + j * n]
                    w[p + i * n] = c * x - sn * y
                    w[p + j * n] = sn * x + c * y
        if not rotated:
            break
    for i in range(n):
        x = 0.0
        for p in range(n):
            x += w[p + i * n] * w[p + i * n]
        s[i] = sqrt(x)
    for i in range(1, n):  # insertion sort, descending
        x = s[i]
        j = i - 1
        while j >= 0 and s[j] < x:
            s[j + 1] = s[j]
            j -= 1
        s[j + 1] = x


def singular_values(a):
    """The singular values of :func:`_singular_values` for a square float64 matrix of size ≤ 6
    (for tests against LAPACK's SVD)."""
    b = np.asfortranarray(a, dtype=np.float64)
    if b.ndim != 2 or b.shape[0] != b.shape[1] or not 1 <= b.shape[0] <= MAX_TASK:
        raise ValueError("a must be a square matrix of size 1..6")
    out = np.empty(b.shape[0])
    _singular_values(_data(b), b.shape[0], _data(out))
    return out


cdef inline void _sym(double* a, int n) noexcept:
    """a ← (a + aᵀ) / 2 (column-major n × n)."""
    cdef int i, j
    cdef double s
    for j in range(n):
        for i in range(j):
            s = 0.5 * (a[i + j * n] + a[j + i * n])
            a[i + j * n] = s
            a[j + i * n] = s


cdef class ContactCore:
    """The contact-consistent terms of one state that a control step needs, built by
    :func:`contact_core` (notation of :mod:`wbc.dynamics.contact_terms`); its arrays are the ones
    stored in the contact terms' cache. Nothing is written after :func:`contact_core` returns.

    Attributes (read-only arrays): ``task_map`` L_M E (k × m: the torques of least Γᵀ Φ Γ whose
    constrained acceleration is that of a unit task force), ``task_accel`` (A_c⁻¹ Jᵀ)_a (k × m: the
    constrained task acceleration of Γ is its transpose times Γ), ``gram_factor`` the Cholesky
    factor of D_cᵀ E = (A_c⁻¹ Jᵀ)_aᵀ L_M E (m × m), ``holding`` Γ_h (k), ``inverse_task_inertia``
    Λ_t⁻¹ (m × m), ``bias`` λ₀ (n_c), ``whitened_contacts`` W = L⁻ᵀ J_cᵀ (nv × n_c, L the
    tree-sparse factor, A = Lᵀ L), ``contact_jacobian`` J_c (a copy).
    """

    cdef readonly int nv, nb, k, m, nc
    cdef readonly cnp.ndarray task_map, task_accel, gram_factor, holding, inverse_task_inertia, bias
    cdef readonly cnp.ndarray whitened_contacts, contact_jacobian
    cdef readonly FusedCore core
    cdef double* lc  # owned: Cholesky factor of the Jacobi-scaled Λ_c⁻¹ (n_c × n_c), the scaling
    cdef double* dsc
    cdef double* dinv  # 1 / diagonal of the factor
    cdef int* chain  # the chain (its deepest coordinate, −1: dense) of each column of W
    cdef bint ready
    cdef cnp.ndarray _last_qdd, _last_posture  # the last posture solve (controllers share a state)
    cdef double _last_ridge

    def __init__(self):
        raise TypeError("a ContactCore is built by wbc._fused.contact_core()")

    def __dealloc__(self):
        PyMem_Free(self.lc)

    cdef int _ready(self) except -1:
        if not self.ready:
            raise ValueError("this ContactCore was not built by contact_core()")
        return 0

    cdef void _lower(self, double* x) noexcept:
        """x ← L⁻¹ D x (n_c; the reciprocal diagonal of L is stored: no divisions)."""
        cdef int i, p, n = self.nc
        cdef const double* L = self.lc
        cdef double s
        for i in range(n):
            s = x[i] * self.dsc[i]
            for p in range(i):
                s -= L[i + p * n] * x[p]
            x[i] = s * self.dinv[i]

    cdef void _lam(self, double* x) noexcept:
        """x ← Λ_c x = D (L Lᵀ)⁻¹ D x (n_c)."""
        cdef int i, p, n = self.nc
        cdef const double* L = self.lc
        cdef double s
        self._lower(x)
        for i in range(n - 1, -1, -1):
            s = x[i]
            for p in range(i + 1, n):
                s -= L[p + i * n] * x[p]
            x[i] = s * self.dinv[i]
        for i in range(n):
            x[i] *= self.dsc[i]

    cdef double _quad(self, double* x) noexcept:
        """xᵀ Λ_c x = ‖L⁻¹ D x‖² (n_c; x is overwritten)."""
        cdef int r
        cdef double s = 0.0
        self._lower(x)
        for r in range(self.nc):
            s += x[r] * x[r]
        return s

    cdef void _wt(self, const double* t, double* out) noexcept:
        """out = Wᵀ t (n_c) for t (nv)."""
        cdef const double* w = _data(self.whitened_contacts)
        cdef int r
        for r in range(self.nc):
            out[r] = _chain_dot(self.core.tree.off, self.core.tree.anc, self.chain[r], self.nv,
                                w + r * self.nv, t)

    cdef void _actuation(self, double* Z) noexcept:
        """Z = L⁻ᵀ Sᵀ (column-major nv × k; column j is zero outside the chain of nb + j)."""
        cdef int j, nv = self.nv, nb = self.nb
        cdef FusedCore fc = self.core
        for j in range(nv * self.k):
            Z[j] = 0.0
        for j in range(self.k):
            Z[nb + j + j * nv] = 1.0
            _fwd_chain(fc.FT, fc.tree.off, fc.tree.anc, Z + j * nv, nb + j)

    def ideal(self, force, tau0=None):
        """Γ₀ + L_M E (D_cᵀ E)⁻¹ (Λ_t⁻¹ F − D_cᵀ L_M⁻¹ Γ₀) (C13 without Γ_h; ``wbc.control.contact_mappings``):
        k-vector, N or N·m. D_cᵀ L_M⁻¹ Γ₀ = (A_c⁻¹ Jᵀ)_aᵀ Γ₀: no factor of M is needed.

        Args:
            force: desired task force F (m; N or N·m), float64.
            tau0: secondary torque Γ₀ (k) or None (zero).
        """
        self._ready()
        _check_vector(force, self.m, "force")
        cdef bint with_tau0 = tau0 is not None
        if with_tau0:
            _check_vector(tau0, self.k, "tau0")
        cdef int m = self.m, k = self.k, i, j
        cdef double x[MAX_TASK]
        cdef double s
        cdef cnp.ndarray f = <cnp.ndarray> force
        cdef const double* li = _data(self.inverse_task_inertia)
        cdef const double* ya = _data(self.task_accel)
        cdef const double* te = _data(self.task_map)
        cdef cnp.ndarray t0
        for i in range(m):
            s = 0.0
            for j in range(m):
                s += li[i + j * m] * _at(f, j)
            x[i] = s
        if with_tau0:
            t0 = <cnp.ndarray> tau0
            for i in range(m):
                s = 0.0
                for j in range(k):
                    s += ya[j + i * k] * _at(t0, j)
                x[i] -= s
        _cho_solve(_data(self.gram_factor), m, x)
        cdef cnp.ndarray tau = _vector(k)
        cdef double* out = _data(tau)
        for j in range(k):
            s = 0.0
            for i in range(m):
                s += te[j + i * k] * x[i]
            out[j] = s
        if with_tau0:
            for j in range(k):
                out[j] += _at(t0, j)
        return tau

    def contact_forces(self, tau):
        """λ(Γ) = λ₀ − Λ_c J_c A⁻¹ Sᵀ Γ = λ₀ − Λ_c Wᵀ L⁻ᵀ [0; Γ] (C3): n_c (N, N·m)."""
        self._ready()
        _check_vector(tau, self.k, "tau")
        cdef int nv = self.nv, nb = self.nb, nc = self.nc, i
        cdef cnp.ndarray t = <cnp.ndarray> tau
        cdef FusedCore fc = self.core
        cdef double* z = <double*> PyMem_Malloc((nv + nc) * sizeof(double))
        if z == NULL:
            raise MemoryError()
        cdef double* x = z + nv
        cdef cnp.ndarray out = _vector(nc)
        cdef double* o = _data(out)
        cdef const double* b = _data(self.bias)
        try:
            for i in range(nv):
                z[i] = 0.0 if i < nb else _at(t, i - nb)
            _fwd_cols(fc.FT, fc.tree.off, fc.tree.anc, nv, z, 1)
            self._wt(z, x)
            self._lam(x)
            for i in range(nc):
                o[i] = b[i] - x[i]
        finally:
            PyMem_Free(z)
        return out

    def contact_force_map(self):
        """K = Λ_c J_c A⁻¹ Sᵀ = Λ_c Wᵀ L⁻ᵀ Sᵀ (n_c × k): λ(Γ) = λ₀ − K Γ (C3)."""
        self._ready()
        cdef int nv = self.nv, nc = self.nc, k = self.k, j, r
        cdef double* Z = <double*> PyMem_Malloc((nv * k + nc) * sizeof(double))
        if Z == NULL:
            raise MemoryError()
        cdef double* x = Z + nv * k
        cdef cnp.ndarray out = _fortran(nc, k)
        cdef double* o = _data(out)
        try:
            self._actuation(Z)
            for j in range(k):
                self._wt(Z + j * nv, x)
                self._lam(x)
                for r in range(nc):
                    o[r + j * nc] = x[r]
        finally:
            PyMem_Free(Z)
        return out

    def posture(self, qdd, double ridge):
        """Γ with (Φ_c + ρ I) Γ = S A_c⁻¹ A q̈_d (the posture torques of
        ``wbc.control.contact_controllers``; ρ = ``ridge`` · trace(Φ_c) / k), where
        Φ_c = S A_c⁻¹ Sᵀ = ZᵀZ − Vᵀ Λ_c V with Z = L⁻ᵀ Sᵀ (sparse columns) and V = Wᵀ Z, and
        A_c⁻¹ A q̈_d = q̈_d − L⁻¹ W Λ_c J_c q̈_d (no product with A). None when Φ_c + ρ I has no
        Cholesky factor.

        Args:
            qdd: desired acceleration q̈_d (nv; m/s², rad/s²), float64.
            ridge: relative ridge (> 0).
        """
        self._ready()
        _check_vector(qdd, self.nv, "qdd")
        cdef int nv = self.nv, nb = self.nb, k = self.k, nc = self.nc, i, j, r, u, a, c0
        cdef bint same = self._last_qdd is not None and ridge == self._last_ridge
        if same:  # the same solve as the last one (every contact controller of a step asks)
            for i in range(nv):
                if _at(<cnp.ndarray> qdd, i) != _data(self._last_qdd)[i]:
                    same = False
                    break
            if same:
                return None if self._last_posture is None else self._last_posture.copy()
        cdef FusedCore fc = self.core
        cdef const cnp.npy_intp* off = fc.tree.off
        cdef const cnp.npy_intp* anc = fc.tree.anc
        cdef cnp.ndarray q = <cnp.ndarray> qdd
        cdef const double* jc = _data(self.contact_jacobian)
        cdef const double* w = _data(self.whitened_contacts)
        cdef double* buf = <double*> PyMem_Malloc((nv * k + 2 * k * k + 2 * k * nc + nc + 2 * nv)
                                                  * sizeof(double))
        if buf == NULL:
            raise MemoryError()
        cdef double* Z = buf  # column-major nv × k
        cdef double* phi = Z + nv * k  # column-major k × k
        cdef double* lf = phi + k * k
        cdef double* V = lf + k * k  # column-major n_c × k: Wᵀ Z, then Λ_c Wᵀ Z in VL
        cdef double* VL = V + k * nc
        cdef double* c = VL + k * nc
        cdef double* t = c + nc
        cdef double s, tr = 0.0
        cdef cnp.ndarray out
        try:
            self._actuation(Z)
            for j in range(k):
                self._wt(Z + j * nv, V + j * nc)
                for r in range(nc):
                    VL[r + j * nc] = V[r + j * nc]
                self._lam(VL + j * nc)
            for j in range(k):  # the lower triangle of ZᵀZ − Vᵀ Λ_c V, mirrored
                c0 = nb + j
                for i in range(j, k):
                    s = 0.0
                    for u in range(off[c0], off[c0 + 1]):  # column j of Z lives on chain(c0)
                        a = <int> anc[u]
                        s += Z[a + j * nv] * Z[a + i * nv]
                    for r in range(nc):
                        s -= V[r + i * nc] * VL[r + j * nc]
                    phi[i + j * k] = s
                for i in range(j):
                    phi[i + j * k] = phi[j + i * k]
            for j in range(k):
                tr += phi[j + j * k]
            s = ridge * tr / k
            for j in range(k):
                phi[j + j * k] += s
            for r in range(nc):  # c = Λ_c J_c q̈_d
                s = 0.0
                for i in range(nv):
                    s += jc[r + i * nc] * _at(q, i)
                c[r] = s
            self._lam(c)
            for i in range(nv):  # t = L⁻¹ W c
                s = 0.0
                for r in range(nc):
                    s += w[i + r * nv] * c[r]
                t[i] = s
            _back_cols(fc.FT, off, anc, nv, t, 1)
            out = _vector(k)
            for i in range(k):  # rhs = (q̈_d − t)_a
                _data(out)[i] = _at(q, nb + i) - t[nb + i]
            self._last_qdd = _vector(nv)
            for i in range(nv):
                _data(self._last_qdd)[i] = _at(q, i)
            self._last_ridge = ridge
            if _dense_cholesky(phi, k, lf, k):
                self._last_posture = None
                return None
            _cho_solve(lf, k, _data(out))
            self._last_posture = out.copy()
        finally:
            PyMem_Free(buf)
        return out


def contact_core(FusedCore fc not None, jacobian, jc, h, drift, dict cache not None,
                 double contact_rcond, double hold_rcond, double task_rcond):
    """The contact-consistent terms of one state (module doc of ``wbc.dynamics.contact_terms``)
    from the tree-sparse factor A = Lᵀ L of :func:`core`, filling ``cache`` (a ContactTerms
    ``__dict__``) with ``contact_force_bias`` λ₀, ``_holding`` (Γ_h, residual),
    ``inverse_task_inertia`` Λ_t⁻¹, ``_task_qr`` (R_C, s), ``torque_to_force`` X_c,
    ``normalised_singular_values``, ``_gram``, ``_consistent_gram``, ``unheld_acceleration_norm``,
    ``_pinv_fast`` and ``_cfused`` (the :class:`ContactCore`, for the ideal torques, the contact
    forces and the posture torques).

    Whitened by L⁻ᵀ (any factor A = F Fᵀ gives the module's formulas; F = Lᵀ here): W = L⁻ᵀ J_cᵀ,
    Ĵ = L⁻ᵀ Jᵀ and L⁻ᵀ Sᵀ have the sparsity of the tree (a column of a frame Jacobian is zero
    off the chain of the frame's joint, and so is its solve), so Λ_c⁻¹ = WᵀW (its Cholesky factor
    after Jacobi scaling) and the other Gram matrices cost the chains' depths, not nv. Then
    Ĵ_⊥ = Ĵ − W Λ_c Wᵀ Ĵ, Λ_t⁻¹ = Ĵ_⊥ᵀ Ĵ_⊥, A_c⁻¹ Jᵀ = L⁻¹ Ĵ_⊥, and for a right-hand side
    b ∈ {h, Jᵀ e_j} the torques of least Γᵀ Φ Γ with A_c⁻¹ (Sᵀ Γ − b) = 0 are Γ = b_a − J_c,aᵀ λ, λ
    the minimiser of λᵀ Λ_c⁻¹ λ − 2 λᵀ J_c A⁻¹ b under J_c,bᵀ λ = b_b
    (ΓᵀΦΓ = (b − J_cᵀλ)ᵀ A⁻¹ (b − J_cᵀλ)): λ = Λ_c (c − J_c,b μ), N μ = J_c,bᵀ Λ_c c − b_b,
    N = J_c,bᵀ Λ_c J_c,b = L_b G_b L_bᵀ (G_b = Q₁,b Q₁,bᵀ of the QR path, A_bb = L_b L_bᵀ).

    The pure-Python path decides every rank question: nothing is stored (return value > 0) when
    an rcond estimate of the factor of Λ_c⁻¹ (scaled, or of R₁) is below ``contact_rcond``, that of
    the factor of G_b below ``hold_rcond``, or the task's scale-free singular values (of R_C, of
    D_c R_C⁻¹) or the rcond of the factor of D_cᵀ D_c are below ``task_rcond`` — the caller sets
    these well above the thresholds of the decisions — or when there are more passive
    coordinates than contact rows, fewer actuated coordinates than task rows, or more than 96
    contact rows.

    Args:
        fc: the :class:`FusedCore` of the same state (Y, Λ⁻¹, the factor of A, L⁻ᵀ Jᵀ).
        jacobian: J (m × nv, float64), the task Jacobian ``fc`` was built with.
        jc: J_c (n_c × nv, float64), the stacked contact Jacobians.
        h: h(q, v) (nv; N, N·m).
        drift: J̇_c v (n_c).
        cache: the dict to fill.

    Returns:
        0 (filled), or the step that deferred to the pure-Python path (1 shapes, 2 contacts,
        3 task, 4 holding, 5 the consistent Gram matrix, 6 the rank of X_c).
    """
    fc._ready()
    if type(jc) is not np.ndarray or not _native_double(<cnp.ndarray> jc) \
            or cnp.PyArray_NDIM(<cnp.ndarray> jc) != 2:
        raise ValueError("jc must be a 2-D float64 array (native byte order, aligned)")
    cdef cnp.ndarray JC = <cnp.ndarray> jc
    cdef int nv = fc.nv, nb = fc.nb, k = fc.k, m = fc.m
    cdef int nc = <int> cnp.PyArray_DIM(JC, 0)
    if cnp.PyArray_DIM(JC, 1) != nv:
        raise ValueError("jc must have nv columns")
    if type(jacobian) is not np.ndarray or not _native_double(<cnp.ndarray> jacobian) \
            or cnp.PyArray_NDIM(<cnp.ndarray> jacobian) != 2 \
            or cnp.PyArray_DIM(<cnp.ndarray> jacobian, 0) != m \
            or cnp.PyArray_DIM(<cnp.ndarray> jacobian, 1) != nv:
        raise ValueError("jacobian must be the m × nv float64 task Jacobian")
    cdef cnp.ndarray JT = <cnp.ndarray> jacobian
    cdef Py_ssize_t t0s = cnp.PyArray_STRIDE(JT, 0), t1s = cnp.PyArray_STRIDE(JT, 1)
    cdef char* tjp = <char*> cnp.PyArray_DATA(JT)
    _check_vector(h, nv, "h")
    _check_vector(drift, nc, "drift")
    if nc < 1 or nc > MAX_ROWS or nb > nc or k < m or nv - nc < m:
        return 1
    cdef cnp.ndarray H = <cnp.ndarray> h
    cdef cnp.ndarray DR = <cnp.ndarray> drift
    cdef const cnp.npy_intp* off = fc.tree.off
    cdef const cnp.npy_intp* anc = fc.tree.anc
    cdef ContactCore cc = ContactCore.__new__(ContactCore)
    cc.nv, cc.nb, cc.k, cc.m, cc.nc, cc.core = nv, nb, k, m, nc, fc
    cc.lc = <double*> PyMem_Malloc((nc * nc + 2 * nc) * sizeof(double) + nc * sizeof(int))
    if cc.lc == NULL:
        raise MemoryError()
    cc.dsc = cc.lc + nc * nc
    cc.dinv = cc.dsc + nc
    cc.chain = <int*> (cc.dinv + nc)
    cc.contact_jacobian = _fortran(nc, nv)
    cc.whitened_contacts = _fortran(nv, nc)
    cdef double* J = _data(cc.contact_jacobian)
    cdef double* Wc = _data(cc.whitened_contacts)
    cdef Py_ssize_t s0 = cnp.PyArray_STRIDE(JC, 0), s1 = cnp.PyArray_STRIDE(JC, 1)
    cdef char* jp = <char*> cnp.PyArray_DATA(JC)
    cdef int i, j, r, c, u, c0
    cdef const double* JP = fc.JP
    # work: Ĵ_⊥ (nv × m, row-major), ĥ (nv), δ (nv), Λ_c⁻¹ and the reversed factor (n_c² each),
    # c_J, Z_J (n_c × m), c_h, x (n_c), Q (n_c × nb), N, G_b, L_Gb, L_N (nb²), M y (3 nv)
    cdef double* buf = <double*> PyMem_Malloc(
        (nv * m + 2 * nv + 2 * nc * nc + 2 * nc * m + 2 * nc + nc * nb + 4 * nb * nb + 3 * nv)
        * sizeof(double))
    if buf == NULL:
        raise MemoryError()
    cdef double* JPP = buf
    cdef double* hh = JPP + nv * m
    cdef double* dl = hh + nv
    cdef double* lci = dl + nv
    cdef double* rev = lci + nc * nc
    cdef double* cj = rev + nc * nc
    cdef double* zj = cj + nc * m
    cdef double* ch = zj + nc * m
    cdef double* x = ch + nc
    cdef double* Q = x + nc
    cdef double* N = Q + nc * nb
    cdef double* GB = N + nb * nb
    cdef double* LGB = GB + nb * nb
    cdef double* LN = LGB + nb * nb
    cdef double* ad = LN + nb * nb
    cdef double sm, d, rc_g = 0.0, tr, res2, unheld2
    cdef double sv[MAX_TASK]
    cdef double e[MAX_TASK * MAX_TASK]
    cdef double xm[MAX_TASK]
    cdef double ltf[MAX_TASK * MAX_TASK]
    cdef cnp.ndarray te, hold, lt_inv, rct, xc, lam0, lg_arr, le_arr, s_arr, ns_arr
    cdef double* tp
    cdef double* hp
    cdef double* rr
    cdef double* lt
    cdef double* lg
    cdef double* le
    cdef double* lp
    try:
        # J_c, and W = L⁻ᵀ J_cᵀ column by column on the chain of each row's deepest coordinate
        for r in range(nc):
            c0 = -1
            for i in range(nv):
                d = (<double*> (jp + r * s0 + i * s1))[0]
                J[r + i * nc] = d
                Wc[i + r * nv] = d
                if d != 0.0:
                    c0 = i
            if c0 < 0:
                return 2  # a zero row: J_c is rank deficient
            for i in range(nv):  # mark the chain of c0 in dl, check that the row lives on it
                dl[i] = 0.0
            for u in range(off[c0], off[c0 + 1]):
                dl[anc[u]] = 1.0
            for i in range(nv):
                if Wc[i + r * nv] != 0.0 and dl[i] == 0.0:
                    c0 = -1  # not a frame Jacobian's row: the dense solve
                    break
            cc.chain[r] = c0
            if c0 >= 0:
                _fwd_chain(fc.FT, off, anc, Wc + r * nv, c0)
            else:
                _fwd_cols(fc.FT, off, anc, nv, Wc + r * nv, 1)
        for i in range(nv):  # ĥ = L⁻ᵀ h
            hh[i] = _at(H, i)
        _fwd_cols(fc.FT, off, anc, nv, hh, 1)
        # Λ_c⁻¹ = WᵀW, Jacobi-scaled, its Cholesky factor and rcond
        for c in range(nc):
            for r in range(c, nc):
                lci[r + c * nc] = _chain_dot(off, anc, cc.chain[r], nv, Wc + r * nv, Wc + c * nv)
        for r in range(nc):
            d = lci[r + r * nc]
            if not d > 0.0:
                return 2
            cc.dsc[r] = 1.0 / sqrt(d)
        for c in range(nc):
            for r in range(c, nc):
                lci[r + c * nc] *= cc.dsc[r] * cc.dsc[c]
        if _dense_cholesky(lci, nc, cc.lc, nc):
            return 2
        for r in range(nc):
            cc.dinv[r] = 1.0 / cc.lc[r + r * nc]
        if _trcon(cc.lc, nc) < contact_rcond:
            return 2
        # the unscaled factor (R₁ = (D⁻¹ L)ᵀ up to row signs), reversed into a lower triangle:
        # its rcond estimate is that of R₁ (the 1-norm is invariant under the reversal)
        for j in range(nc * nc):
            rev[j] = 0.0
        for j in range(nc):
            for i in range(j, nc):  # (D⁻¹L)[i, j] → R₁[j, i] → rev[nc-1-j, nc-1-i]
                rev[(nc - 1 - j) + (nc - 1 - i) * nc] = cc.lc[i + j * nc] / cc.dsc[i]
        if _trcon(rev, nc) < contact_rcond:
            return 2
        # c_J = Wᵀ Ĵ = J_c Y, c_h = Wᵀ ĥ, Z_J = Λ_c c_J, λ₀ = Λ_c (c_h − J̇_c v)
        lam0 = _vector(nc)
        lp = _data(lam0)
        for r in range(nc):
            c0 = cc.chain[r]
            for j in range(m):
                sm = 0.0
                if c0 >= 0:
                    for u in range(off[c0], off[c0 + 1]):
                        i = <int> anc[u]
                        sm += Wc[i + r * nv] * JP[i * m + j]
                else:
                    for i in range(nv):
                        sm += Wc[i + r * nv] * JP[i * m + j]
                cj[r + j * nc] = sm
                zj[r + j * nc] = sm
            ch[r] = _chain_dot(off, anc, c0, nv, Wc + r * nv, hh)
            lp[r] = ch[r] - _at(DR, r)
        for j in range(m):
            cc._lam(zj + j * nc)
        cc._lam(lp)
        cc.bias = lam0
        # Ĵ_⊥ = Ĵ − W Z_J, Λ_t⁻¹ = Ĵ_⊥ᵀ Ĵ_⊥, A_c⁻¹ Jᵀ = L⁻¹ Ĵ_⊥
        for i in range(nv):
            for j in range(m):
                sm = JP[i * m + j]
                for r in range(nc):
                    sm -= Wc[i + r * nv] * zj[r + j * nc]
                JPP[i * m + j] = sm
        lt_inv = _fortran(m, m)
        cc.inverse_task_inertia = lt_inv
        lt = _data(lt_inv)
        for j in range(m):
            for r in range(j, m):
                sm = 0.0
                for i in range(nv):
                    sm += JPP[i * m + r] * JPP[i * m + j]
                lt[r + j * m] = sm
                lt[j + r * m] = sm
        _back_cols(fc.FT, off, anc, nv, JPP, m)
        cc.task_accel = _fortran(k, m)
        tp = _data(cc.task_accel)
        for j in range(m):
            for i in range(k):
                tp[i + j * k] = JPP[(nb + i) * m + j]
        # R_C = L_tᵀ (upper) and the scale-free singular values s (of R_C / ‖Ĵ‖_F)
        rct = _fortran(m, m)
        rr = _data(rct)
        if _dense_cholesky(lt, m, ltf, m):
            return 3
        for j in range(m):
            for i in range(m):
                rr[i + j * m] = ltf[j + i * m]
        tr = 0.0
        for j in range(m):
            tr += fc.LI[j + j * m]
        _singular_values(rr, m, sv)
        s_arr = _vector(m)
        for j in range(m):
            _data(s_arr)[j] = sv[j] / (sqrt(tr) if tr > 0.0 else 1.0)
        if not _data(s_arr)[m - 1] >= task_rcond:
            return 3
        # the holding torques and L_M E (the λ-space solves of the doc)
        if nb:
            for j in range(nb):  # Q = Λ_c J_c,b
                for r in range(nc):
                    Q[r + j * nc] = J[r + j * nc]
                cc._lam(Q + j * nc)
            for j in range(nb):
                for i in range(j, nb):
                    sm = 0.0
                    for r in range(nc):
                        sm += J[r + i * nc] * Q[r + j * nc]
                    N[i + j * nb] = sm
                    N[j + i * nb] = sm
            for j in range(nb * nb):  # G_b = L_b⁻¹ N L_b⁻ᵀ
                GB[j] = N[j]
            for j in range(nb):
                _tri_solve(fc.LB, nb, GB + j * nb, False)
            for i in range(nb):
                for j in range(nb):
                    dl[j] = GB[i + j * nb]
                _tri_solve(fc.LB, nb, dl, False)
                for j in range(nb):
                    GB[i + j * nb] = dl[j]
            _sym(GB, nb)
            if _dense_cholesky(GB, nb, LGB, nb):
                return 4
            if _trcon(LGB, nb) < hold_rcond:
                return 4
            for j in range(nb):  # L_N = L_b L_Gb (lower)
                for i in range(j, nb):
                    sm = 0.0
                    for r in range(j, i + 1):
                        sm += fc.LB[i + r * nb] * LGB[r + j * nb]
                    LN[i + j * nb] = sm
                for i in range(j):
                    LN[i + j * nb] = 0.0
        hold = _vector(k)
        cc.holding = hold
        hp = _data(hold)
        te = _fortran(k, m)
        cc.task_map = te
        for c in range(m + 1):  # c = m: the holding torques (b = h); else b = Jᵀ e_c
            for r in range(nc):
                x[r] = ch[r] if c == m else cj[r + c * nc]
            cc._lam(x)  # x = Λ_c c
            if nb:
                for j in range(nb):  # J_c,bᵀ Λ_c c − b_b
                    sm = 0.0
                    for r in range(nc):
                        sm += J[r + j * nc] * x[r]
                    dl[j] = sm - (_at(H, j) if c == m else (<double*> (tjp + c * t0s + j * t1s))[0])
                _cho_solve(LN, nb, dl)
                for r in range(nc):  # λ = Λ_c c − Q μ
                    sm = x[r]
                    for j in range(nb):
                        sm -= Q[r + j * nc] * dl[j]
                    x[r] = sm
            for i in range(k):  # Γ = b_a − J_c,aᵀ λ
                sm = _at(H, nb + i) if c == m else (<double*> (tjp + c * t0s + (nb + i) * t1s))[0]
                for r in range(nc):
                    sm -= J[r + (nb + i) * nc] * x[r]
                if c == m:
                    hp[i] = sm
                else:
                    _data(te)[i + c * k] = sm
        # δ = Sᵀ Γ_h − h + J_cᵀ λ_h (zero to rounding; x holds λ_h) for the residual
        for i in range(nv):
            sm = (hp[i - nb] if i >= nb else 0.0) - _at(H, i)
            for r in range(nc):
                sm += J[r + i * nc] * x[r]
            dl[i] = sm
        # ‖A_c⁻¹ δ‖_A² = ‖L⁻ᵀδ‖² − (Wᵀ L⁻ᵀ δ)ᵀ Λ_c (Wᵀ L⁻ᵀ δ); ‖P_⊥ ĥ‖² = ‖ĥ‖² − c_hᵀ Λ_c c_h
        _fwd_cols(fc.FT, off, anc, nv, dl, 1)
        res2 = 0.0
        for i in range(nv):
            res2 += dl[i] * dl[i]
        cc._wt(dl, x)
        res2 -= cc._quad(x)
        unheld2 = 0.0
        for i in range(nv):
            unheld2 += hh[i] * hh[i]
        for r in range(nc):
            x[r] = ch[r]
        unheld2 -= cc._quad(x)
        # D_cᵀ E = (A_c⁻¹ Jᵀ)_aᵀ L_M E and its factor
        le_arr = _fortran(m, m)
        le = _data(le_arr)
        for j in range(m):
            for i in range(m):
                sm = 0.0
                for r in range(k):
                    sm += tp[r + i * k] * _data(te)[r + j * k]
                e[i + j * m] = sm
        _sym(e, m)
        if _dense_cholesky(e, m, le, m):
            return 5
        cc.gram_factor = le_arr
        # D_cᵀ D_c = (A_c⁻¹Jᵀ)_aᵀ M (A_c⁻¹Jᵀ)_a, its factor L_G and rcond, and the singular values
        # of D_c R_C⁻¹ (those of R_C⁻ᵀ L_G = L_t⁻¹ L_G)
        for j in range(m):
            fc._inertia_times(tp + j * k, ad, ad + nv)
            for i in range(j, m):
                sm = 0.0
                for r in range(k):
                    sm += tp[r + i * k] * ad[r]
                e[i + j * m] = sm
                e[j + i * m] = sm
        lg_arr = _fortran(m, m)
        lg = _data(lg_arr)
        if _dense_cholesky(e, m, lg, m):
            return 6
        rc_g = _trcon(lg, m)
        if rc_g < task_rcond:
            return 6
        for j in range(m):
            for i in range(m):
                xm[i] = lg[i + j * m]
            _tri_solve(ltf, m, xm, False)
            for i in range(m):
                e[i + j * m] = xm[i]
        ns_arr = _vector(m)
        _singular_values(e, m, _data(ns_arr))
        if not _data(ns_arr)[m - 1] >= task_rcond:
            return 6
        # X_c = Λ_t (A_c⁻¹ Jᵀ)_aᵀ (m × k)
        xc = _fortran(m, k)
        for i in range(k):
            for j in range(m):
                xm[j] = tp[i + j * k]
            _cho_solve(ltf, m, xm)
            for j in range(m):
                _data(xc)[j + i * m] = xm[j]
    finally:
        PyMem_Free(buf)

    cache["contact_force_bias"] = cc.bias
    cache["_holding"] = (cc.holding, sqrt(res2) if res2 > 0.0 else 0.0)
    cache["_pinv_fast"] = True
    cache["inverse_task_inertia"] = cc.inverse_task_inertia
    cache["_task_qr"] = (rct, s_arr)
    cache["_task_ok"] = True
    cache["torque_to_force"] = xc
    cache["normalised_singular_values"] = ns_arr
    cache["_gram"] = (lg_arr, rc_g)
    cache["_consistent_gram"] = (le_arr, 1.0, None)
    cache["unheld_acceleration_norm"] = sqrt(unheld2) if unheld2 > 0.0 else 0.0
    cache["_cfused"] = cc
    cc.ready = True
    return 0



# ------------------------------------------------------------------------------ the plant's RK4
def dexpinv(theta, xi, lie):
    """ξ + ½ [Θ, ξ] + 1/12 [Θ, [Θ, ξ]] on the free-flyer blocks starting at the indices ``lie``, ξ
    elsewhere (a new array): ``wbc.sim.plant.Plant._dexpinv``, the same operations in the same
    order. ``theta`` and ``xi``: 1-D float64 of the same size."""
    cdef const double[::1] th = theta
    cdef const double[::1] x = xi
    if th.shape[0] != x.shape[0]:
        raise ValueError("dexpinv: theta and xi must have the same size")
    out = np.array(xi, dtype=np.float64, copy=True)
    cdef double[::1] o = out
    cdef Py_ssize_t i, n = x.shape[0]
    cdef double mv0, mv1, mv2, mw0, mw1, mw2, nv0, nv1, nv2, nw0, nw1, nw2
    cdef double a0, a1, a2, a3, a4, a5
    for i in lie:
        if i < 0 or i + 6 > n:
            raise ValueError("dexpinv: a free-flyer block outside the vector")
        mv0, mv1, mv2, mw0, mw1, mw2 = th[i], th[i + 1], th[i + 2], th[i + 3], th[i + 4], th[i + 5]
        nv0, nv1, nv2, nw0, nw1, nw2 = x[i], x[i + 1], x[i + 2], x[i + 3], x[i + 4], x[i + 5]
        a0 = mw1 * nv2 - mw2 * nv1 + mv1 * nw2 - mv2 * nw1
        a1 = mw2 * nv0 - mw0 * nv2 + mv2 * nw0 - mv0 * nw2
        a2 = mw0 * nv1 - mw1 * nv0 + mv0 * nw1 - mv1 * nw0
        a3 = mw1 * nw2 - mw2 * nw1
        a4 = mw2 * nw0 - mw0 * nw2
        a5 = mw0 * nw1 - mw1 * nw0
        o[i] = nv0 + 0.5 * a0 + (mw1 * a2 - mw2 * a1 + mv1 * a5 - mv2 * a4) / 12.0
        o[i + 1] = nv1 + 0.5 * a1 + (mw2 * a0 - mw0 * a2 + mv2 * a3 - mv0 * a5) / 12.0
        o[i + 2] = nv2 + 0.5 * a2 + (mw0 * a1 - mw1 * a0 + mv0 * a4 - mv1 * a3) / 12.0
        o[i + 3] = nw0 + 0.5 * a3 + (mw1 * a5 - mw2 * a4) / 12.0
        o[i + 4] = nw1 + 0.5 * a4 + (mw2 * a3 - mw0 * a5) / 12.0
        o[i + 5] = nw2 + 0.5 * a5 + (mw0 * a4 - mw1 * a3) / 12.0
    return out



def rk4_stage(theta, xi, a, v, double c, lie):
    """One stage of the plant's RK4 on a free-flyer robot: (f, θ', ξ') with f = dexpinv(θ, ξ),
    θ' = c f and ξ' = c a + v (each a new array; the NumPy expressions' operations, in their
    order). All 1-D float64 of one size."""
    f = dexpinv(theta, xi, lie)
    cdef const double[::1] fv = f
    cdef const double[::1] av = a
    cdef const double[::1] vv = v
    cdef Py_ssize_t i, n = fv.shape[0]
    if av.shape[0] != n or vv.shape[0] != n:
        raise ValueError("rk4_stage: the vectors must have one size")
    th = np.empty(n)
    xn = np.empty(n)
    cdef double[::1] tv = th
    cdef double[::1] xv = xn
    for i in range(n):
        tv[i] = c * fv[i]
        xv[i] = c * av[i] + vv[i]
    return f, th, xn


def rk4_combine(v, f2, f3, f4, a1, a2, a3, a4, double c):
    """The end of the plant's RK4 step: (s, v') with s = ((f2 + f3)·2 + v + f4)·c and
    v' = ((a2 + a3)·2 + a1 + a4)·c + v (new arrays; the NumPy expressions' operations, in their
    order). All 1-D float64 of one size."""
    cdef const double[::1] vv = v
    cdef const double[::1] p2 = f2
    cdef const double[::1] p3 = f3
    cdef const double[::1] p4 = f4
    cdef const double[::1] b1 = a1
    cdef const double[::1] b2 = a2
    cdef const double[::1] b3 = a3
    cdef const double[::1] b4 = a4
    cdef Py_ssize_t i, n = vv.shape[0]
    if (p2.shape[0] != n or p3.shape[0] != n or p4.shape[0] != n or b1.shape[0] != n
            or b2.shape[0] != n or b3.shape[0] != n or b4.shape[0] != n):
        raise ValueError("rk4_combine: the vectors must have one size")
    s = np.empty(n)
    vn = np.empty(n)
    cdef double[::1] sv = s
    cdef double[::1] wv = vn
    cdef double x
    for i in range(n):
        x = p2[i] + p3[i]
        x = x * 2.0
        x = x + vv[i]
        x = x + p4[i]
        sv[i] = x * c
        x = b2[i] + b3[i]
        x = x * 2.0
        x = x + b1[i]
        x = x + b4[i]
        x = x * c
        wv[i] = x + vv[i]
    return s, vn

# ------------------------------------------------------------------------------ the QP's first solve
# the box-constrained QP of the ``qp`` controller and its lexicographic first solve
include "_fused_box.pxi"
