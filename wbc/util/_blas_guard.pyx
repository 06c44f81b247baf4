# cython: language_level=3, boundscheck=False, wraparound=False
"""Compiled entry and exit of :func:`wbc.util.threads.single_blas_thread`.

The guard wraps every public per-step call of the library, whose cost for a small robot is a
few µs: through ``ctypes``, setting one BLAS to one thread and back costs about 1 µs per library
(two are loaded: NumPy's and SciPy's OpenBLAS), as much as a step of the two-mass robot. Here the
libraries' own C functions are called through pointers, a few ns each.

Each library is driven by one function ``int f(int n)`` that sets its thread count to ``n`` and
returns the previous count — OpenBLAS's ``openblas_set_num_threads_local`` (OpenBLAS ≥ 0.3.27):
the outermost :func:`enter` sets one thread and keeps the previous counts, the matching
:func:`leave` puts them back. Libraries without such a function (MKL, BLIS, older OpenBLAS) stay
on the Python path of :mod:`wbc.util.threads`.

The depth counter and the saved counts are module state; every function here runs with the GIL
held and calls no Python code, so each call is atomic with respect to other Python threads.
"""

ctypedef int (*set_threads_t)(int) noexcept nogil

cdef enum:
    MAX_LIBRARIES = 16

cdef set_threads_t _set[MAX_LIBRARIES]
cdef int _saved[MAX_LIBRARIES]
cdef int _count = 0
cdef int _depth = 0
cdef Py_ssize_t _modules = -1  # len(sys.modules) when the libraries were configured


def configure(addresses, Py_ssize_t modules):
    """Use the set-and-return-previous functions at ``addresses`` (ints, C function pointers)
    from now on; ``modules`` is ``len(sys.modules)`` at the scan that found them.

    Returns False (and changes nothing) while a guarded block is open: the caller retries.
    """
    global _count, _modules
    cdef Py_ssize_t i, n = len(addresses)
    if _depth != 0:
        return False
    if n > MAX_LIBRARIES:
        raise ValueError(f"at most {MAX_LIBRARIES} BLAS libraries, got {n}")
    for i in range(n):
        if addresses[i] == 0:
            raise ValueError("a null function address")
    for i in range(n):
        _set[i] = <set_threads_t><size_t>addresses[i]
    _count = <int>n
    _modules = modules
    return True


def disable():
    """Stop using the compiled guard: :func:`enter` refuses until the next :func:`configure`.

    Returns False (and changes nothing) while a guarded block is open: the caller retries.
    """
    global _count, _modules
    if _depth != 0:
        return False
    _count = 0
    _modules = -1
    return True


def enter(Py_ssize_t modules):
    """Open a guarded block: the outermost one sets every configured library to one thread.

    Returns False (and opens nothing) when no block is open and ``modules`` differs from the count
    at :func:`configure`: modules were imported since, a new BLAS may be loaded, the caller
    rescans first.
    """
    global _depth
    cdef int i
    if _depth == 0:
        if modules != _modules:
            return False
        for i in range(_count):
            _saved[i] = _set[i](1)
    _depth += 1
    return True


def leave():
    """Close a guarded block: the outermost one puts back the counts saved by :func:`enter`."""
    global _depth
    cdef int i
    if _depth <= 0:
        raise RuntimeError("leave() without a matching enter()")
    _depth -= 1
    if _depth == 0:
        for i in range(_count - 1, -1, -1):
            _set[i](_saved[i])


def depth():
    """The number of open guarded blocks."""
    return _depth
