"""One BLAS thread inside our calls, whatever the process's BLAS settings are outside them.

The matrices of a control step are small (nv ≤ a few dozen): OpenBLAS worker threads cost more
than they save there, and on a loaded machine a worker that waits for a core turns a 10 µs call
into milliseconds. NumPy's and SciPy's OpenBLAS start with one thread per core unless the user
set ``OPENBLAS_NUM_THREADS=1`` before importing them. :func:`single_blas_thread` sets every
loaded BLAS to one thread on entry and puts back the user's thread counts on exit. The command
line runs every command inside it, and :class:`wbc.control.wholebody.WholeBodyController` each
solve. The other per-step library calls need no guard: they call only BLAS and LAPACK routines
that keep matrices of this size on the calling thread (``wbc.util.linalg.trtrs`` replaces LAPACK's
``dtrtrs``, which does not; ``docs/performance.md`` has the measurements). A user can wrap a
control loop of their own in the guard.

:func:`threadpoolctl.threadpool_limits` does the same but scans the loaded shared libraries at
every call (about 1.5 ms here); this module scans once, with :class:`threadpoolctl.ThreadpoolController`,
and again only when new modules have been imported since (a new BLAS may have been loaded). The
guard is reentrant and counts its depth: only the outermost entry touches the libraries (two
calls of each BLAS's ``get``/``set_num_threads``, a few µs), nested ones cost a counter. The
command line enters it once around a whole command, so inside it every guarded call is nested.

Where every loaded BLAS has a set-and-return-previous call (OpenBLAS ≥ 0.3.27, as NumPy's and
SciPy's wheels ship) and the compiled :mod:`wbc.util._blas_guard` is built, the entry and exit run
there (a few ns per library instead of about 1 µs through ``ctypes``); otherwise, and with
``WBC_PURE_PYTHON=1``, here.
"""

from __future__ import annotations

import ctypes
import functools
import os
import sys
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any, TypeVar

import numpy  # noqa: F401  (loaded before the scan: its BLAS is the one the library calls)
import scipy.linalg  # noqa: F401  (SciPy ships its own OpenBLAS)

F = TypeVar("F", bound=Callable[..., Any])

try:
    from wbc.util import _blas_guard as _compiled
except ImportError:  # the extension did not build: the Python path
    _compiled = None
if os.environ.get("WBC_PURE_PYTHON", "") not in ("", "0"):
    _compiled = None

_lock = threading.Lock()
_depth = 0
_libraries: list[tuple[Callable[[], int], Callable[[int], None]]] = []  # (get, set) per BLAS
_scanned_modules = -1  # len(sys.modules) at the last scan
_saved: list[tuple[Callable[[int], None], int]] = []  # (set, the user's count) while held
_use_compiled = False  # the last scan configured the compiled guard: entry and exit run there


def _fast_calls(lib: Any) -> tuple[Callable[[], int], Callable[[int], None]]:
    """(get, set) of one library's thread count: OpenBLAS's own functions through ctypes when its
    pool is its own pthreads one (a fraction of a µs a call), threadpoolctl's methods otherwise
    (OpenMP-threaded OpenBLAS, MKL, BLIS, FlexiBLAS)."""
    if lib.internal_api == "openblas" and getattr(lib, "threading_layer", "") == "pthreads":
        for prefix in ("", "scipy_"):
            for suffix in ("", "64_", "_64"):
                get = getattr(lib.dynlib, f"{prefix}openblas_get_num_threads{suffix}", None)
                put = getattr(lib.dynlib, f"{prefix}openblas_set_num_threads{suffix}", None)
                if get is not None and put is not None:
                    get.restype, get.argtypes = ctypes.c_int, []
                    put.restype, put.argtypes = None, [ctypes.c_int]
                    return get, put
    return lib.get_num_threads, lib.set_num_threads


def _set_local_address(lib: Any, get: Callable[[], int]) -> int | None:
    """Address of the library's ``openblas_set_num_threads_local`` (sets the count, returns the
    previous one), checked on the library itself with its own ``get``; None where it has none."""
    if lib.internal_api != "openblas" or getattr(lib, "threading_layer", "") != "pthreads":
        return None
    for prefix in ("", "scipy_"):
        for suffix in ("", "64_", "_64"):
            func = getattr(lib.dynlib, f"{prefix}openblas_set_num_threads_local{suffix}", None)
            if func is None:
                continue
            func.restype, func.argtypes = ctypes.c_int, [ctypes.c_int]
            previous = func(1)
            ok = get() == 1
            ok = func(previous) == 1 and get() == previous and ok
            if ok:
                return ctypes.cast(func, ctypes.c_void_p).value
    return None


def _blas_libraries() -> list[tuple[Callable[[], int], Callable[[int], None]]]:
    """(get, set) of each loaded BLAS library, rescanned when modules were imported since the
    last scan. A scan also decides where entry and exit run: in the compiled guard where every
    library has a set-and-return-previous call, here otherwise. That switch is made only while
    no block is open on either path (no scan while the Python path's depth is above 0;
    :func:`wbc.util._blas_guard.configure` and ``disable`` refuse while a compiled block is open);
    the scan is then retried at the next call. Called with ``_lock`` held."""
    global _libraries, _scanned_modules, _use_compiled
    if len(sys.modules) == _scanned_modules or _depth != 0:
        return _libraries  # up to date, or a block on the Python path is open: not now
    from threadpoolctl import ThreadpoolController

    libs = [lib for lib in ThreadpoolController().lib_controllers if lib.user_api == "blas"]
    calls = [_fast_calls(lib) for lib in libs]
    modules = len(sys.modules)
    use_compiled = False
    if _compiled is not None:
        addresses = [_set_local_address(lib, get) for lib, (get, _) in zip(libs, calls, strict=True)]
        use_compiled = all(a is not None for a in addresses)
        if use_compiled and not _compiled.configure(addresses, modules):
            return _libraries  # a compiled block is open: the previous set stays for now
        if not use_compiled and _use_compiled and not _compiled.disable():
            return _libraries
    _libraries, _scanned_modules, _use_compiled = calls, modules, use_compiled
    return _libraries


def _enter() -> bool:
    """Open a block; True when it was opened in the compiled guard (pass it to :func:`_exit`)."""
    if _use_compiled and _compiled.enter(len(sys.modules)):
        return True
    return _enter_python()


def _enter_python() -> bool:
    """Entry when the compiled guard is not in use, or refused (modules were imported since its
    scan and none of its blocks is open): rescan, then enter where the scan says."""
    global _depth, _scanned_modules
    with _lock:
        while _use_compiled or _depth == 0:
            if _depth == 0:
                _blas_libraries()
            if not _use_compiled:
                break
            # while the compiled guard is in use no Python-path block is open (_depth == 0): a
            # refusal means modules were imported since its scan, or since this one
            if _compiled.enter(len(sys.modules)):
                return True
            _scanned_modules = -1  # scan again (it then configures, or a compiled block is open)
        _depth += 1
        if _depth > 1:
            return False
        for get, put in _libraries:
            n = get()
            if n is not None and n != 1:
                _saved.append((put, n))
                put(1)
        return False


def _exit(compiled: bool) -> None:
    """Close the block :func:`_enter` opened (``compiled``: its return value)."""
    global _depth
    if compiled:
        _compiled.leave()
        return
    with _lock:
        _depth -= 1
        if _depth > 0:
            return
        while _saved:
            put, n = _saved.pop()
            put(n)


@contextmanager
def single_blas_thread() -> Iterator[None]:
    """Every loaded BLAS runs one thread inside the block; the previous counts come back after it.

    Reentrant; the process-wide BLAS setting is shared by all Python threads, so the count is
    restored when the last thread inside a guarded block leaves it.
    """
    compiled = _enter()
    try:
        yield
    finally:
        _exit(compiled)


def blas_single_threaded(func: F) -> F:
    """Decorator: ``func`` runs under :func:`single_blas_thread`."""

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        compiled = _enter()
        try:
            return func(*args, **kwargs)
        finally:
            _exit(compiled)

    return wrapper  # type: ignore[return-value]


def blas_thread_counts() -> list[int]:
    """The current thread count of each loaded BLAS library (what a user's code would get)."""
    with _lock:
        libraries = _blas_libraries()
    return [get() for get, _ in libraries]


def set_blas_thread_counts(counts: list[int]) -> None:
    """Set each loaded BLAS library's thread count (in the order of :func:`blas_thread_counts`):
    a fraction of a µs per library, for benchmarks that switch between counts from call to call.
    Outside :func:`single_blas_thread` only (inside it the guard's restore would undo it)."""
    with _lock:
        libraries = _blas_libraries()
    if len(counts) != len(libraries):
        raise ValueError(f"{len(libraries)} BLAS libraries are loaded, got {len(counts)} counts")
    for (_, put), n in zip(libraries, counts, strict=True):
        put(int(n))


__all__ = ["blas_single_threaded", "blas_thread_counts", "set_blas_thread_counts", "single_blas_thread"]
