# The compiled first solve of the ``qp`` controller (included by ``_fused.pyx``; plain C loops,
# no BLAS: the sizes are a robot's actuator count k and a task dimension m ≤ 6).
#
# ``box_qp``: a box-constrained QP by an active-set method (primal–dual rounds, then a primal
# phase). ``lexicographic_box``: the ``qp`` controller's lexicographic problem at a new state —
# the working set of its ε-QP by that method, then the exact optimum on the working set, with the
# KKT test of ``wbc.control.active_set.ActiveSet`` (notation of ``wbc.control.qp``).
# ------------------------------------------------------------------------------ box-constrained QP

cdef inline double _dot4(const double* a, const double* b, int n) noexcept:
    """Σ a_i b_i with four partial sums (the loop is otherwise bound by the latency of one
    addition chain)."""
    cdef double s0 = 0.0, s1 = 0.0, s2 = 0.0, s3 = 0.0
    cdef int i = 0
    while i + 4 <= n:
        s0 += a[i] * b[i]
        s1 += a[i + 1] * b[i + 1]
        s2 += a[i + 2] * b[i + 2]
        s3 += a[i + 3] * b[i + 3]
        i += 4
    while i < n:
        s0 += a[i] * b[i]
        i += 1
    return (s0 + s1) + (s2 + s3)


cdef int _chol_rows(const double* A, double* L, int n) noexcept:
    """L (lower, stored by rows: L[i n + p]) = Cholesky factor of the symmetric n × n A
    (column-major, lower triangle read): every inner product runs along two rows, contiguous.
    Returns 0, or 1 + the column where A is not numerically positive definite."""
    cdef int i, j
    cdef double s, d
    for j in range(n):
        s = A[j + j * n] - _dot4(L + j * n, L + j * n, j)
        if not s > 0.0:
            return j + 1
        d = sqrt(s)
        L[j * n + j] = d
        for i in range(j + 1, n):
            L[i * n + j] = (A[i + j * n] - _dot4(L + i * n, L + j * n, j)) / d
    return 0


cdef void _chol_rows_solve(const double* L, int n, double* x) noexcept:
    """x ← (L Lᵀ)⁻¹ x for the row-stored factor of :func:`_chol_rows`."""
    cdef int i, p
    cdef double s
    for i in range(n):
        x[i] = (x[i] - _dot4(L + i * n, x, i)) / L[i * n + i]
    for i in range(n - 1, -1, -1):
        s = x[i] / L[i * n + i]
        x[i] = s
        for p in range(i):
            x[p] -= L[i * n + p] * s


cdef int _box_eqp(const double* H, const double* g, const double* lb, const double* ub,
                  const signed char* side, int n, double* z, double* work, int* free_idx) noexcept:
    """z ← argmin ½ zᵀ H z + gᵀ z with the held coordinates (side ±1) at their bound and the free
    ones (side 0) unconstrained: one Cholesky solve of H_FF. ``work`` holds 2 n² + n doubles.
    Returns 0, or 1 when H_FF is not numerically positive definite."""
    cdef int i, j, r, c, nf = 0
    cdef double s
    cdef double* hff = work
    cdef double* lf = work + n * n
    cdef double* rhs = work + 2 * n * n
    for i in range(n):
        if side[i] > 0:
            z[i] = ub[i]
        elif side[i] < 0:
            z[i] = lb[i]
        else:
            free_idx[nf] = i
            nf += 1
    if nf == 0:
        return 0
    for r in range(nf):
        i = free_idx[r]
        s = -g[i]
        for j in range(n):  # (H symmetric: column i, contiguous)
            if side[j] != 0:
                s -= H[j + i * n] * z[j]
        rhs[r] = s
        for c in range(r, nf):
            hff[c + r * nf] = H[free_idx[c] + i * n]
    if _chol_rows(hff, lf, nf) != 0:
        return 1
    _chol_rows_solve(lf, nf, rhs)
    for r in range(nf):
        z[free_idx[r]] = rhs[r]
    return 0


cdef inline double _box_mu(const double* H, const double* g, const double* z, int n, int i) noexcept:
    """−(H z + g)_i: the multiplier of coordinate i held at a bound (≥ 0 at ub, ≤ 0 at lb)."""
    # (H symmetric: column i, contiguous)
    return -(g[i] + _dot4(H + i * n, z, n))


cdef int _box_solve(const double* h, const double* gv, const double* lo, const double* up,
                    signed char* sd, int n, int pdas_rounds, int max_steps, double* x,
                    double* work, int* idx, int* solves) noexcept:
    """The active-set method of :func:`box_qp` (column-major H; ``work``: 2 n² + 2 n doubles,
    ``idx``: n ints). Returns 0 at a KKT point x (to rounding), 1 when not converged, 2 when a
    working-set matrix H_FF is not numerically positive definite."""
    cdef double* xt = work + 2 * n * n + n
    cdef int i, j, it = 0, worst, changed
    cdef double scale = 1.0, gmax = 1.0, ptol, dtol, mu, v, wv, alpha, d
    for i in range(n):
        if isfinite(lo[i]) and fabs(lo[i]) > scale:
            scale = fabs(lo[i])
        if isfinite(up[i]) and fabs(up[i]) > scale:
            scale = fabs(up[i])
        if fabs(gv[i]) > gmax:
            gmax = fabs(gv[i])
        if (sd[i] > 0 and not isfinite(up[i])) or (sd[i] < 0 and not isfinite(lo[i])):
            sd[i] = 0  # a coordinate cannot be held at an infinite bound
    ptol = 1e-12 * scale
    dtol = 1e-13 * gmax
    # primal–dual rounds
    for _ in range(pdas_rounds):
        it += 1
        if _box_eqp(h, gv, lo, up, sd, n, x, work, idx) != 0:
            solves[0] = it
            return 2
        changed = 0
        for i in range(n):
            if sd[i] == 0:
                if x[i] > up[i] + ptol:
                    sd[i] = 2
                    changed = 1
                elif x[i] < lo[i] - ptol:
                    sd[i] = -2
                    changed = 1
            else:
                mu = _box_mu(h, gv, x, n, i)
                if (sd[i] > 0 and mu < -dtol) or (sd[i] < 0 and mu > dtol):
                    sd[i] = 3
                    changed = 1
        for i in range(n):  # the round's changes at once
            if sd[i] == 2:
                sd[i] = 1
            elif sd[i] == -2:
                sd[i] = -1
            elif sd[i] == 3:
                sd[i] = 0
        if not changed:
            solves[0] = it
            return 0
    # primal phase from the last point clipped into the box
    for i in range(n):
        if x[i] >= up[i]:
            x[i], sd[i] = up[i], 1
        elif x[i] <= lo[i]:
            x[i], sd[i] = lo[i], -1
        else:
            sd[i] = 0
    for _ in range(max_steps):
        it += 1
        if _box_eqp(h, gv, lo, up, sd, n, xt, work, idx) != 0:
            solves[0] = it
            return 2
        alpha = 1.0
        j = -1
        for i in range(n):
            if sd[i] == 0:
                d = xt[i] - x[i]
                if d > 0.0 and up[i] - x[i] < alpha * d:
                    alpha, j = (up[i] - x[i]) / d, i
                elif d < 0.0 and lo[i] - x[i] > alpha * d:
                    alpha, j = (lo[i] - x[i]) / d, i
        if j >= 0:  # blocked: move to the bound and hold it
            if alpha < 0.0:
                alpha = 0.0
            for i in range(n):
                if sd[i] == 0:
                    x[i] += alpha * (xt[i] - x[i])
            if xt[j] > x[j]:
                x[j], sd[j] = up[j], 1
            else:
                x[j], sd[j] = lo[j], -1
            continue
        memcpy(x, xt, n * sizeof(double))
        worst, wv = -1, dtol
        for i in range(n):
            if sd[i] != 0:
                mu = _box_mu(h, gv, x, n, i)
                v = -mu if sd[i] > 0 else mu
                if v > wv:
                    worst, wv = i, v
        if worst < 0:
            solves[0] = it
            return 0
        sd[worst] = 0
    solves[0] = it
    return 1


cdef inline int _check_side(object side, Py_ssize_t n) except -1:
    if type(side) is not np.ndarray or cnp.PyArray_TYPE(<cnp.ndarray> side) != cnp.NPY_INT8 \
            or cnp.PyArray_NDIM(<cnp.ndarray> side) != 1 or cnp.PyArray_DIM(<cnp.ndarray> side, 0) != n \
            or not cnp.PyArray_IS_C_CONTIGUOUS(<cnp.ndarray> side) \
            or not cnp.PyArray_ISWRITEABLE(<cnp.ndarray> side):
        raise ValueError(f"side must be a writeable contiguous int8 vector of size {n}")
    return 0


cdef inline int _check_fmatrix(object a, Py_ssize_t rows, Py_ssize_t cols, str what) except -1:
    if type(a) is not np.ndarray or not _native_double(<cnp.ndarray> a) \
            or cnp.PyArray_NDIM(<cnp.ndarray> a) != 2 or cnp.PyArray_DIM(<cnp.ndarray> a, 0) != rows \
            or cnp.PyArray_DIM(<cnp.ndarray> a, 1) != cols \
            or not cnp.PyArray_IS_F_CONTIGUOUS(<cnp.ndarray> a):
        raise ValueError(f"{what} must be a Fortran-ordered float64 {rows} x {cols} matrix")
    return 0


cdef inline int _check_cvector(object x, Py_ssize_t n, str what) except -1:
    _check_vector(x, n, what)
    if not cnp.PyArray_IS_C_CONTIGUOUS(<cnp.ndarray> x):
        raise ValueError(f"{what} must be contiguous")
    return 0


def box_qp(H, g, lb, ub, side, int pdas_rounds, int max_steps):
    """min ½ zᵀ H z + gᵀ z subject to lb ≤ z ≤ ub, for a symmetric positive definite H (n × n,
    contiguous; infinite bounds allowed), by an active-set method from the working set ``side``
    (int8, +1 held at ub, −1 at lb, 0 free; updated in place to the final working set).

    Up to ``pdas_rounds`` primal–dual rounds (solve on the working set, hold every free
    coordinate beyond a bound, release every held one of wrong-sign multiplier); if they have not
    settled, a primal active-set phase from their last point clipped into the box (move towards
    the working set's minimiser up to the first bound met, which is then held; at the minimiser
    release the held coordinate of the worst multiplier), which cannot cycle barring exact ties,
    up to ``max_steps`` solves. Each solve is one Cholesky factorisation of H_FF (plain C, no BLAS:
    n is a robot's actuator count).

    Returns:
        (z, solves, converged): the last point (n), the number of linear solves, and whether the
        KKT conditions hold at it to rounding (the caller verifies the answer it derives).
    """
    if type(H) is not np.ndarray or not _native_double(<cnp.ndarray> H) \
            or cnp.PyArray_NDIM(<cnp.ndarray> H) != 2:
        raise ValueError("H must be a float64 matrix (native byte order, aligned)")
    cdef int n = <int> cnp.PyArray_DIM(<cnp.ndarray> H, 0)
    if cnp.PyArray_DIM(<cnp.ndarray> H, 1) != n or not (
            cnp.PyArray_IS_C_CONTIGUOUS(<cnp.ndarray> H) or cnp.PyArray_IS_F_CONTIGUOUS(<cnp.ndarray> H)):
        raise ValueError("H must be a square contiguous matrix")
    _check_cvector(g, n, "g")
    _check_cvector(lb, n, "lb")
    _check_cvector(ub, n, "ub")
    _check_side(side, n)
    out = _vector(n)
    cdef double* buf = <double*> PyMem_Malloc((2 * n * n + 2 * n + 1) * sizeof(double))
    cdef int* idx = <int*> PyMem_Malloc((n + 1) * sizeof(int))
    cdef int solves = 0, status
    if buf == NULL or idx == NULL:
        PyMem_Free(buf)
        PyMem_Free(idx)
        raise MemoryError()
    try:
        # H symmetric: its C and Fortran layouts read alike
        status = _box_solve(_data(<cnp.ndarray> H), _data(<cnp.ndarray> g), _data(<cnp.ndarray> lb),
                            _data(<cnp.ndarray> ub), <signed char*> cnp.PyArray_DATA(<cnp.ndarray> side),
                            n, pdas_rounds, max_steps, _data(out), buf, idx, &solves)
    finally:
        PyMem_Free(buf)
        PyMem_Free(idx)
    return out, solves, status == 0


# ---------------------------------------------------------------------- the lexicographic problem
ctypedef struct _Lex:
    int n, m                  # actuators k, task dimension m
    const double* LM          # L_M (k × k, lower): M = L_M L_Mᵀ = Φ⁻¹
    const double* JT          # Ĵᵀ = L_M D (k × m)
    const double* LG          # L_G (m × m, lower): G = Dᵀ D, or NULL
    const double* Lc          # L_c (m × m, lower): Λ⁻¹ = L_c L_cᵀ
    const double* F           # F_d (m)
    const double* gam         # Γ*, the ideal torques (k)
    const double* T0          # Γ₀ (k) or NULL
    const double* lo
    const double* up          # the limits (k)
    const double* lot
    const double* upt         # the limits widened by a free torque's tolerance (k)
    bint reachable_ok         # L_G well conditioned: E = D L_G⁻ᵀ orthonormal
    double* HP                # Pᵀ P = Y_a Λ Y_aᵀ (k × k)
    double* gP                # −Pᵀ p = −Y_a F (k)
    double* PHI               # Φ (k × k), once ``phi_ready``
    double* Ri                # L_M⁻¹ (k × k)
    double* mdiag             # diag(M) (k)
    bint phi_ready
    double* A1                # k × k scratch: N[:, a]
    double* A2                # k × k scratch: N_aa, the free block of Pᵀ P
    double* A3                # k × k scratch: a Cholesky factor
    double* A4                # k × k scratch: the null-space basis Z
    double* v1                # k-vectors
    double* v2
    double* v3
    double* vm                # m-vector
    int* held
    int* freei
    int* perm


cdef void _lex_phi(_Lex* d) noexcept:
    """Φ = L_M⁻ᵀ L_M⁻¹ (one triangular inverse and one product)."""
    cdef int n = d.n, i, j, p
    cdef double s
    cdef const double* LM = d.LM
    cdef double* Ri = d.Ri
    if d.phi_ready:
        return
    cdef double* inv = d.PHI  # (1 / diag(L_M) for a moment: Φ is written after L_M⁻¹)
    for p in range(n):
        inv[p] = 1.0 / LM[p + p * n]
    for j in range(n):  # column j of L_M⁻¹: forward substitution by columns of L_M (contiguous)
        for i in range(n):
            Ri[i + j * n] = 0.0
        Ri[j + j * n] = 1.0
        for p in range(j, n):
            s = Ri[p + j * n] * inv[p]
            Ri[p + j * n] = s
            if s != 0.0:
                for i in range(p + 1, n):
                    Ri[i + j * n] -= LM[i + p * n] * s
    for j in range(n):
        for i in range(j, n):
            s = _dot4(Ri + i + i * n, Ri + i + j * n, n - i)  # rows ≥ i of columns i and j
            d.PHI[i + j * n] = s
            d.PHI[j + i * n] = s
    d.phi_ready = True


cdef void _lex_secondary_gradient(_Lex* d, const double* x, double* g) noexcept:
    """g = Φ (Γ − Γ₀): the secondary's gradient in the Φ metric (on the primary's minimisers it
    differs from the H₂ form's by a term in the range of Pᵀ, which the primary's multiplier
    absorbs)."""
    cdef int n = d.n, i, j
    cdef double s
    _lex_phi(d)
    for i in range(n):  # (Φ symmetric: column i)
        s = _dot4(d.PHI + i * n, x, n)
        if d.T0 != NULL:
            s -= _dot4(d.PHI + i * n, d.T0, n)
        g[i] = s


cdef int _pivoted_cholesky(double* W, int n, int* perm, int* rank) noexcept:
    """In place, W (n × n symmetric, unit diagonal, column-major) = Πᵀ L Lᵀ Π by symmetric
    pivoting (largest remaining diagonal first): L in the lower triangle of the first ``rank``
    columns (in pivot order), perm[j] the original index of pivot j. A remaining diagonal of at
    most 1e-13 ends the factorisation (rank; the rounding of an exactly dependent column leaves
    ~1e-16); one in (1e-13, 1e-10) is no clear rank decision: returns 1 (else 0)."""
    cdef int i, j, p, q, t
    cdef double dmax, s
    for i in range(n):
        perm[i] = i
    rank[0] = n
    for j in range(n):
        p, dmax = j, W[j + j * n]
        for i in range(j + 1, n):
            if W[i + i * n] > dmax:
                p, dmax = i, W[i + i * n]
        if not dmax >= 1e-10:
            if dmax <= 1e-13:
                rank[0] = j
                return 0
            return 1
        if p != j:  # swap rows and columns j and p of the full matrix
            for q in range(n):
                s = W[j + q * n]
                W[j + q * n] = W[p + q * n]
                W[p + q * n] = s
            for q in range(n):
                s = W[q + j * n]
                W[q + j * n] = W[q + p * n]
                W[q + p * n] = s
            t = perm[j]
            perm[j] = perm[p]
            perm[p] = t
        s = sqrt(dmax)
        W[j + j * n] = s
        for i in range(j + 1, n):
            W[i + j * n] /= s
        for q in range(j + 1, n):
            for i in range(j + 1, n):
                W[i + q * n] -= W[i + j * n] * W[q + j * n]
    return 0


cdef void _lower_solve(const double* L, int ld, int r, double* x) noexcept:
    """x ← L⁻¹ x for the leading r × r lower block of L (leading dimension ld)."""
    cdef int i, p
    cdef double s
    for i in range(r):
        s = x[i]
        for p in range(i):
            s -= L[i + p * ld] * x[p]
        x[i] = s / L[i + i * ld]


cdef void _upper_solve(const double* L, int ld, int r, double* x) noexcept:
    """x ← L⁻ᵀ x for the leading r × r lower block of L (leading dimension ld)."""
    cdef int i, p
    cdef double s
    for i in range(r - 1, -1, -1):
        s = x[i]
        for p in range(i + 1, r):
            s -= L[p + i * ld] * x[p]
        x[i] = s / L[i + i * ld]


cdef int _lex_exact(_Lex* d, const signed char* sd, double* x) noexcept:
    """The exact optimum of the lexicographic problem on the working set ``sd`` in x, verified by
    the KKT conditions of ``ActiveSet``: returns 0 (verified), 1 (not verified here: a limit to
    add or release, or a decision left to the caller)."""
    cdef int n = d.n, mm = d.m, na = 0, nf = 0, i, j, l, r, c, p0, rank, nz
    cdef double s, top, bot, thr, tol1, tol2, gmax
    cdef int* held = d.held
    cdef int* freei = d.freei
    cdef double* NFA = d.A1
    cdef double* W = d.A2
    cdef double* LN = d.A3
    cdef double* Z = d.A4
    cdef double* w = d.v1
    cdef double* cn = d.v2
    cdef double* g = d.v3
    cdef double* vm = d.vm
    cdef bint weak
    for i in range(n):
        if sd[i] != 0:
            held[na] = i
            na += 1
            x[i] = d.up[i] if sd[i] > 0 else d.lo[i]
        else:
            freei[nf] = i
            nf += 1
    if na == 0:
        return 1  # the ideal torques, which are beyond a limit (else the caller would not ask)
    if not d.reachable_ok:
        return 1
    # the force reachable with this working set: Γ = Γ* + N[:, a] w, N = M − Ĵᵀ G⁻¹ Ĵ
    if na <= n - mm:
        for r in range(na):
            j = held[r]
            for l in range(mm):
                vm[l] = d.JT[j + l * n]
            _cho_solve(d.LG, mm, vm)
            # N[:, j] = M[:, j] − Ĵᵀ G⁻¹ Ĵ[:, j], M[:, j] = Σ_{p ≤ j} L_M[:, p] L_M[j, p]
            for i in range(n):
                NFA[i + r * n] = 0.0
            for p0 in range(j + 1):
                s = d.LM[j + p0 * n]
                if s != 0.0:
                    for i in range(p0, n):
                        NFA[i + r * n] += d.LM[i + p0 * n] * s
            for l in range(mm):
                s = vm[l]
                for i in range(n):
                    NFA[i + r * n] -= d.JT[i + l * n] * s
        for c in range(na):
            for r in range(c, na):
                W[r + c * na] = NFA[held[r] + c * n]
        if _chol_rows(W, LN, na) == 0:
            for r in range(na):
                if not LN[r * na + r] * LN[r * na + r] >= 1e-8 * d.mdiag[held[r]]:
                    break
            else:
                for r in range(na):
                    w[r] = x[held[r]] - d.gam[held[r]]
                _chol_rows_solve(LN, na, w)
                top, bot = -INFINITY, INFINITY
                for r in range(na):
                    s = w[r] if sd[held[r]] > 0 else -w[r]
                    if s > top:
                        top = s
                    if s < bot:
                        bot = s
                if top > 0.0:
                    thr = 1e-9 * (top if top > -bot else -bot)
                    for r in range(na):
                        s = w[r] if sd[held[r]] > 0 else -w[r]
                        if not s <= thr:
                            return 1  # a held torque to release (or not a number)
                for r in range(nf):
                    i = freei[r]
                    s = d.gam[i]
                    for c in range(na):
                        s += NFA[i + c * n] * w[c]
                    if not (d.lot[i] <= s <= d.upt[i]):
                        return 1  # a free torque beyond a limit
                    x[i] = s
                return 0
    # the force unreachable: the free torques minimise the force error (normal equations in the
    # column-normalised Pᵀ P, rank by pivoted Cholesky), then the secondary among them
    if nf:
        for r in range(nf):
            s = d.HP[freei[r] + freei[r] * n]
            cn[r] = sqrt(s) if s > 0.0 else 1.0
        for c in range(nf):
            for r in range(nf):
                W[r + c * nf] = d.HP[freei[r] + freei[c] * n] / (cn[r] * cn[c])
        if _pivoted_cholesky(W, nf, d.perm, &rank) != 0:
            return 1
        # particular solution: the pivots' torques (normalised u = cn ∘ x_f), the others zero
        for j in range(nf):
            r = d.perm[j]
            i = freei[r]
            s = -d.gP[i]
            for c in range(na):
                s -= d.HP[held[c] + i * n] * x[held[c]]
            w[j] = s / cn[r]
        _lower_solve(W, nf, rank, w)
        _upper_solve(W, nf, rank, w)
        for j in range(nf):
            r = d.perm[j]
            x[freei[r]] = w[j] / cn[r] if j < rank else 0.0
        nz = nf - rank
        if nz:
            # Z = Πᵀ [−L11⁻ᵀ L21ᵀ; I] in u, then in x_f (÷ cn): ZᵀΦ_ffZ y = −Zᵀ g_f
            for c in range(nz):
                for j in range(rank):
                    w[j] = W[rank + c + j * nf]  # column c of L21ᵀ
                _upper_solve(W, nf, rank, w)
                for j in range(nf):
                    Z[j + c * nf] = 0.0
                for j in range(rank):
                    r = d.perm[j]
                    Z[r + c * nf] = -w[j] / cn[r]
                r = d.perm[rank + c]
                Z[r + c * nf] = 1.0 / cn[r]
            _lex_secondary_gradient(d, x, g)
            for c in range(nz):  # LN: ZᵀΦ_ffZ (nz × nz), w: −Zᵀ g_f
                s = 0.0
                for r in range(nf):
                    s -= Z[r + c * nf] * g[freei[r]]
                w[c] = s
                for l in range(c, nz):
                    s = 0.0
                    for r in range(nf):
                        if Z[r + c * nf] != 0.0:
                            for p0 in range(nf):
                                s += Z[r + c * nf] * d.PHI[freei[r] + freei[p0] * n] * Z[p0 + l * nf]
                    NFA[l + c * nz] = s
            if _dense_cholesky(NFA, nz, LN, nz) != 0:
                return 1
            _cho_solve(LN, nz, w)
            for r in range(nf):
                s = 0.0
                for c in range(nz):
                    s += Z[r + c * nf] * w[c]
                x[freei[r]] += s
        for r in range(nf):
            i = freei[r]
            if not (d.lot[i] <= x[i] <= d.upt[i]):
                return 1  # a free torque beyond a limit
    # primary multipliers of the held torques, column-normalised (> tol1: wrong sign)
    s = 0.0
    for i in range(mm):
        top = 0.0
        for l in range(i, mm):
            top += d.Lc[l + i * mm] * d.F[l]
        if fabs(top) > s:
            s = fabs(top)
    tol1 = 1e-9 * (s if s > 1e-300 else 1e-300)
    weak = False
    for r in range(na):
        i = held[r]
        s = d.gP[i] + _dot4(d.HP + i * n, x, n)  # (Pᵀ P symmetric: column i)
        top = d.HP[i + i * n]
        top = sqrt(top) if top > 0.0 else 1.0
        s = s / top if sd[i] > 0 else -s / top
        if not s <= tol1:
            return 1  # a held torque to release (or not a number)
        if s >= -tol1:
            weak = True
        w[r] = s
    if not weak:
        return 0
    # zero primary multipliers: the secondary's, g_a − (Pᵀ P)_af μ with (Pᵀ P)_ff μ = g_f
    _lex_secondary_gradient(d, x, g)
    gmax = 0.0
    for i in range(n):
        if fabs(g[i]) > gmax:
            gmax = fabs(g[i])
    tol2 = 1e-8 * (gmax if gmax > 1e-300 else 1e-300)
    if nf:
        for j in range(nf):
            r = d.perm[j]
            Z[j] = g[freei[r]] / cn[r] if j < rank else 0.0
        _lower_solve(W, nf, rank, Z)
        _upper_solve(W, nf, rank, Z)
        for j in range(nf):
            r = d.perm[j]
            LN[r] = Z[j] / cn[r] if j < rank else 0.0  # μ in the free order
    for r in range(na):
        if w[r] < -tol1:
            continue
        i = held[r]
        s = g[i]
        for c in range(nf):
            s -= d.HP[i + freei[c] * n] * LN[c]
        s = s if sd[i] > 0 else -s
        if not s <= tol2:
            return 1  # a held torque to release (secondary level; or not a number)
    return 0


def lexicographic_box(ya, lc, lm, jhat_t, lg, ideal, force, tau0, lower, upper, lower_tol,
                      upper_tol, side, previous, previous_ideal, double near, double eps_rel,
                      bint reachable_ok, int pdas_rounds, int max_steps):
    """The lexicographic problem of the ``qp`` controller at one state
    (:mod:`wbc.control.active_set`, notation of :mod:`wbc.control.qp`): the exact optimum on a
    working set, found from the ε-QP's, verified by the KKT conditions.

    Inputs (Fortran-ordered matrices): Y_a (k × m), L_c (m × m, lower, Λ⁻¹ = L_c L_cᵀ), L_M
    (k × k, lower, M = L_M L_Mᵀ = Φ⁻¹), Ĵᵀ = L_M D (k × m), L_G (m × m, lower Cholesky factor of
    G = Dᵀ D), the ideal torques Γ* (k), F_d (m), Γ₀ (k or None), the limits and the limits
    widened by the tolerance of a free torque (k each); ``side`` (int8, k, writeable) receives the
    final working set; ``previous`` (int8, k, or None) is the previous step's active set and
    ``previous_ideal`` (k or None) that step's ideal torques.

    1. The first working set: ``previous`` if given and the ideal torques moved by at most
       ``near`` times their largest magnitude since (or ``previous_ideal`` is None), else the
       limits the ideal torques exceed; the exact optimum on it.
    2. If that is not verified: the ε-QP ½ Γᵀ (Y_a Λ Y_aᵀ + ε Φ) Γ − (Y_a F + ε Φ Γ₀)ᵀ Γ
       over the box, ε = ``eps_rel`` · trace(Y_a Λ Y_aᵀ) / trace(Φ) (the secondary in the Φ
       metric: on the primary's minimisers it differs from the H₂ form by a term the primary's
       multiplier absorbs, so the limit ε → 0 is the lexicographic optimum), Jacobi-scaled, by
       the method of :func:`box_qp` from ``side``; then the exact optimum on its working set.

    The exact optimum on a working set: if it leaves the force reachable (at most k − m torques
    held, N_aa positive definite with pivot² ≥ 1e-8 M_ii), Γ = Γ* + N[:, a] w with
    N_aa w = x_a − Γ*_a, N = M − Ĵᵀ G⁻¹ Ĵ; else the least-squares force error on the free torques
    (normal equations in Y_a Λ Y_aᵀ, column-normalised, rank by pivoted Cholesky), then the
    secondary in its null space. The KKT conditions are those of
    :class:`wbc.control.active_set.ActiveSet`: free torques within the widened limits, the held
    ones' multipliers of the right sign (w; else the primary ones, column-normalised, and where
    they are zero the secondary ones). ``reachable_ok`` False (L_G ill conditioned) leaves every
    exact solve to the caller.

    Returns:
        (Γ, solves, status): status 0: Γ is the verified optimum (clipped into the limits);
        1: ``side`` is the ε-QP's working set but the exact solve on it was not verified here
        (Γ None); 2: the ε-QP did not converge (Γ None). ``solves``: the linear solves.
    """
    cdef Py_ssize_t k = cnp.PyArray_DIM(<cnp.ndarray> ideal, 0) \
        if type(ideal) is np.ndarray and cnp.PyArray_NDIM(<cnp.ndarray> ideal) == 1 else -1
    cdef Py_ssize_t m = cnp.PyArray_DIM(<cnp.ndarray> force, 0) \
        if type(force) is np.ndarray and cnp.PyArray_NDIM(<cnp.ndarray> force) == 1 else -1
    if k <= 0 or m <= 0 or m > MAX_TASK:
        raise ValueError("ideal and force must be non-empty float64 vectors (m ≤ 6)")
    _check_cvector(ideal, k, "ideal")
    _check_cvector(force, m, "force")
    _check_fmatrix(ya, k, m, "ya")
    _check_fmatrix(lc, m, m, "lc")
    _check_fmatrix(lm, k, k, "lm")
    _check_fmatrix(jhat_t, k, m, "jhat_t")
    _check_fmatrix(lg, m, m, "lg")
    if tau0 is not None:
        _check_cvector(tau0, k, "tau0")
    _check_cvector(lower, k, "lower")
    _check_cvector(upper, k, "upper")
    _check_cvector(lower_tol, k, "lower_tol")
    _check_cvector(upper_tol, k, "upper_tol")
    _check_side(side, k)
    if previous is not None:
        if type(previous) is not np.ndarray or cnp.PyArray_TYPE(<cnp.ndarray> previous) != cnp.NPY_INT8 \
                or cnp.PyArray_NDIM(<cnp.ndarray> previous) != 1 \
                or cnp.PyArray_DIM(<cnp.ndarray> previous, 0) != k \
                or not cnp.PyArray_IS_C_CONTIGUOUS(<cnp.ndarray> previous):
            raise ValueError(f"previous must be a contiguous int8 vector of size {k}")
        if previous_ideal is not None:
            _check_cvector(previous_ideal, k, "previous_ideal")
    cdef int n = <int> k, mm = <int> m
    cdef Py_ssize_t kk = k * k
    cdef double* buf = <double*> PyMem_Malloc((11 * kk + 14 * k + m * k + 2 * m + 8) * sizeof(double))
    cdef int* ibuf = <int*> PyMem_Malloc((4 * k + 4) * sizeof(int))
    if buf == NULL or ibuf == NULL:
        PyMem_Free(buf)
        PyMem_Free(ibuf)
        raise MemoryError()
    cdef _Lex d
    cdef const double* Y = _data(<cnp.ndarray> ya)
    d.n, d.m = n, mm
    d.LM = _data(<cnp.ndarray> lm)
    d.JT = _data(<cnp.ndarray> jhat_t)
    d.LG = _data(<cnp.ndarray> lg)
    d.Lc = _data(<cnp.ndarray> lc)
    d.F = _data(<cnp.ndarray> force)
    d.gam = _data(<cnp.ndarray> ideal)
    d.T0 = _data(<cnp.ndarray> tau0) if tau0 is not None else NULL
    d.lo = _data(<cnp.ndarray> lower)
    d.up = _data(<cnp.ndarray> upper)
    d.lot = _data(<cnp.ndarray> lower_tol)
    d.upt = _data(<cnp.ndarray> upper_tol)
    d.reachable_ok = reachable_ok
    d.HP = buf
    d.PHI = d.HP + kk
    d.Ri = d.PHI + kk
    d.A1 = d.Ri + kk
    d.A2 = d.A1 + kk
    d.A3 = d.A2 + kk
    d.A4 = d.A3 + kk
    cdef double* Hs = d.A4 + kk            # the scaled ε-QP Hessian
    cdef double* work = Hs + kk            # 2 k² + 2 k (the box method's)
    cdef double* B = work + 2 * kk + 2 * k  # Λ Y_aᵀ, m × k
    d.gP = B + m * k
    d.mdiag = d.gP + k
    d.v1 = d.mdiag + k
    d.v2 = d.v1 + k
    d.v3 = d.v2 + k
    cdef double* gs = d.v3 + k
    cdef double* dsc = gs + k
    cdef double* lbs = dsc + k
    cdef double* ubs = lbs + k
    cdef double* z = ubs + k
    cdef double* x = z + k
    d.vm = x + k
    d.phi_ready = False
    d.held = ibuf
    d.freei = ibuf + k + 1
    d.perm = d.freei + k + 1
    cdef int* idx = d.perm + k + 1
    cdef signed char* sd = <signed char*> cnp.PyArray_DATA(<cnp.ndarray> side)
    cdef int i, j, l, p0, solves = 0, status
    cdef double s, tr_hp = 0.0, tr_phi = 0.0, eps
    cdef const double* pi
    cdef bint warm
    try:
        # Λ Y_aᵀ (columns by Cholesky solves with L_c), Pᵀ P = Y_a Λ Y_aᵀ, −Y_a F, diag(M)
        for i in range(n):
            for l in range(mm):
                B[l + i * mm] = Y[i + l * n]
            _cho_solve(d.Lc, mm, B + i * mm)
        for j in range(n):
            for i in range(j, n):
                s = 0.0
                for l in range(mm):
                    s += Y[i + l * n] * B[l + j * mm]
                d.HP[i + j * n] = s
                d.HP[j + i * n] = s
            s = 0.0
            for l in range(mm):
                s += Y[j + l * n] * d.F[l]
            d.gP[j] = -s
            tr_hp += d.HP[j + j * n]
            s = 0.0
            for p0 in range(j + 1):
                s += d.LM[j + p0 * n] * d.LM[j + p0 * n]
            d.mdiag[j] = s
        # the first working set: the previous step's active set at a nearby state, else the
        # limits the ideal torques exceed
        warm = previous is not None
        if warm and previous_ideal is not None:
            pi = _data(<cnp.ndarray> previous_ideal)
            s = 0.0
            tr_phi = 0.0
            for i in range(n):
                if fabs(d.gam[i] - pi[i]) > s:
                    s = fabs(d.gam[i] - pi[i])
                if fabs(d.gam[i]) > tr_phi:
                    tr_phi = fabs(d.gam[i])
            warm = s <= near * tr_phi
            tr_phi = 0.0
        if warm:
            memcpy(sd, cnp.PyArray_DATA(<cnp.ndarray> previous), n * sizeof(signed char))
        else:
            for i in range(n):
                sd[i] = 1 if d.gam[i] > d.up[i] else (-1 if d.gam[i] < d.lo[i] else 0)
        for i in range(n):
            if (sd[i] > 0 and not isfinite(d.up[i])) or (sd[i] < 0 and not isfinite(d.lo[i])):
                sd[i] = 0  # a torque cannot be held at an infinite limit
        solves = 1
        if _lex_exact(&d, sd, x) == 0:
            tau = _clipped(x, d.lo, d.up, n)
            if tau is not None:
                return tau, solves, 0
        # the ε-QP, Jacobi-scaled (z = Γ / d)
        _lex_phi(&d)
        for j in range(n):
            tr_phi += d.PHI[j + j * n]
        if not (tr_hp > 0.0 and tr_phi > 0.0 and isfinite(tr_hp) and isfinite(tr_phi)):
            return None, solves, 2
        eps = eps_rel * tr_hp / tr_phi
        for i in range(n):
            s = d.HP[i + i * n] + eps * d.PHI[i + i * n]
            if not s > 0.0:
                return None, solves, 2
            dsc[i] = 1.0 / sqrt(s)
        for j in range(n):
            s = d.gP[j]
            if d.T0 != NULL:
                for l in range(n):
                    s -= eps * d.PHI[l + j * n] * d.T0[l]
            gs[j] = dsc[j] * s
            lbs[j] = d.lo[j] / dsc[j]
            ubs[j] = d.up[j] / dsc[j]
            for i in range(n):
                Hs[i + j * n] = dsc[i] * (d.HP[i + j * n] + eps * d.PHI[i + j * n]) * dsc[j]
        status = _box_solve(Hs, gs, lbs, ubs, sd, n, pdas_rounds, max_steps, z, work, idx, &j)
        solves += j
        if status != 0:
            return None, solves, 2
        solves += 1  # the exact solve on its working set
        if _lex_exact(&d, sd, x) == 0:
            tau = _clipped(x, d.lo, d.up, n)
            if tau is not None:
                return tau, solves, 0
        return None, solves, 1
    finally:
        PyMem_Free(buf)
        PyMem_Free(ibuf)


cdef object _clipped(const double* x, const double* lo, const double* up, int n):
    """x clipped into [lo, up], as a new vector; None if x is not finite."""
    cdef int i
    for i in range(n):
        if not isfinite(x[i]):
            return None
    out = _vector(n)
    cdef double* o = _data(out)
    for i in range(n):
        o[i] = x[i] if x[i] < up[i] else up[i]
        if o[i] < lo[i]:
            o[i] = lo[i]
    return out
