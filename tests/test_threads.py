"""One BLAS thread inside our calls, the user's thread counts outside them."""

from __future__ import annotations

import os
import threading

import pytest
from threadpoolctl import threadpool_info, threadpool_limits

import wbc.cli.app as app
from wbc.util import threads
from wbc.util.threads import blas_single_threaded, blas_thread_counts, single_blas_thread


def _counts() -> list[int]:
    """The BLAS thread counts as threadpoolctl itself reports them (not through our module)."""
    return [d["num_threads"] for d in threadpool_info() if d["user_api"] == "blas"]


@pytest.fixture
def two_threads():
    """Every BLAS at two threads for the test, whatever the environment set."""
    if not _counts():
        pytest.fail("no BLAS library found by threadpoolctl: NumPy and SciPy ship OpenBLAS")
    with threadpool_limits(limits=2, user_api="blas"):
        assert set(_counts()) == {2}
        yield


def test_guard_sets_one_thread_and_restores_the_users_count(two_threads):
    with single_blas_thread():
        assert set(_counts()) == {1}
        with single_blas_thread():  # nested: still one, and the outer exit restores
            assert set(_counts()) == {1}
        assert set(_counts()) == {1}
    assert set(_counts()) == {2}
    assert blas_thread_counts() == _counts()


def test_decorator_restores_on_error(two_threads):
    @blas_single_threaded
    def fails():
        assert set(_counts()) == {1}
        raise ValueError("inside")

    with pytest.raises(ValueError, match="inside"):
        fails()
    assert set(_counts()) == {2}


def test_guard_held_by_two_threads_restores_when_the_last_leaves(two_threads):
    inside, release = threading.Event(), threading.Event()

    def worker():
        with single_blas_thread():
            inside.set()
            release.wait(60)

    t = threading.Thread(target=worker)
    t.start()
    assert inside.wait(60)
    with single_blas_thread():
        assert set(_counts()) == {1}
    assert set(_counts()) == {1}  # the worker still holds it
    release.set()
    t.join(60)
    assert set(_counts()) == {2}


def test_every_cli_command_runs_with_one_blas_thread(two_threads, monkeypatch, capsys):
    seen = []
    monkeypatch.setattr(app, "_cmd_robots", lambda args: seen.append(_counts()) or 0)
    assert app.main(["robots"]) == 0
    assert seen == [[1] * len(seen[0])]
    assert set(_counts()) == {2}  # the caller's setting is back


def test_the_compiled_guard_is_used_where_it_is_built(two_threads):
    """NumPy's and SciPy's OpenBLAS (≥ 0.3.27) have the set-and-return-previous call: with the
    extension built, entry and exit run in it (the Python path costs about 1 µs per library).
    WBC_PURE_PYTHON=1 turns it off on purpose."""
    if os.environ.get("WBC_PURE_PYTHON", "") not in ("", "0"):
        assert threads._compiled is None
        return
    if threads._compiled is None:
        pytest.fail("wbc.util._blas_guard is not built: run `python setup.py build_ext --inplace`")
    with single_blas_thread():
        assert threads._use_compiled
        assert threads._compiled.depth() == 1
        assert set(_counts()) == {1}
    assert threads._compiled.depth() == 0
    assert set(_counts()) == {2}


def _import_a_new_module(monkeypatch) -> None:
    """A module import (sys.modules grows): a new BLAS may have come with it."""
    import sys
    import types

    name = f"_wbc_test_module_{len(sys.modules)}"
    monkeypatch.setitem(sys.modules, name, types.ModuleType(name))


def test_an_import_inside_a_block_rescans_at_the_next_entry_and_restores(two_threads, monkeypatch):
    import sys

    with single_blas_thread():
        _import_a_new_module(monkeypatch)
        with single_blas_thread():  # nested: no rescan while a block is open
            assert set(_counts()) == {1}
        assert threads._scanned_modules != len(sys.modules)
    assert set(_counts()) == {2}
    with single_blas_thread():
        assert set(_counts()) == {1}
    assert set(_counts()) == {2}
    assert threads._scanned_modules == len(sys.modules)


@pytest.mark.parametrize("mode", ["no extension", "a BLAS without the call"])
def test_the_python_path_sets_and_restores(two_threads, monkeypatch, mode):
    """Without the extension (or where a library lacks the set-and-return-previous call) the
    guard runs in Python, with the same effect; a later scan switches back."""
    if mode == "no extension":
        if threads._compiled is not None:
            assert threads._compiled.disable()
        monkeypatch.setattr(threads, "_compiled", None)
        monkeypatch.setattr(threads, "_use_compiled", False)
    else:
        monkeypatch.setattr(threads, "_set_local_address", lambda lib, get: None)
    _import_a_new_module(monkeypatch)  # the next entry rescans
    with single_blas_thread():
        assert not threads._use_compiled
        with single_blas_thread():
            assert set(_counts()) == {1}
        assert set(_counts()) == {1}
    assert set(_counts()) == {2}
    monkeypatch.undo()
    threads._scanned_modules = -1  # as after an import: the next entry rescans
    with single_blas_thread():
        assert threads._use_compiled == (threads._compiled is not None)
        assert set(_counts()) == {1}
    assert set(_counts()) == {2}


def test_compiled_leave_without_enter_is_refused():
    guard = pytest.importorskip("wbc.util._blas_guard", reason="the extension is not built")
    assert guard.depth() == 0
    with pytest.raises(RuntimeError, match="without a matching enter"):
        guard.leave()
    assert guard.depth() == 0


def test_set_blas_thread_counts_sets_each_library(two_threads):
    from wbc.util.threads import set_blas_thread_counts

    n = len(blas_thread_counts())
    set_blas_thread_counts([1] * n)
    assert set(_counts()) == {1}
    set_blas_thread_counts([2] * n)
    assert set(_counts()) == {2}
    with pytest.raises(ValueError, match="BLAS libraries are loaded"):
        set_blas_thread_counts([1] * (n + 1))


def test_no_switch_to_the_compiled_guard_while_a_python_block_is_open(two_threads, monkeypatch):
    import sys

    """A scan (here through blas_thread_counts, after an import) while a block is open on the
    Python path does not switch the mode: the block's exit restores the counts, and the next
    guarded call, after another import, returns."""
    monkeypatch.setattr(threads, "_set_local_address", lambda lib, get: None)
    _import_a_new_module(monkeypatch)
    cm = single_blas_thread()
    cm.__enter__()
    try:
        assert not threads._use_compiled and threads._depth == 1
        monkeypatch.undo()  # the call is back; a scan now could configure the compiled guard
        _import_a_new_module(monkeypatch)
        _import_a_new_module(monkeypatch)  # (undo removed the first one: the count must change)
        assert threads._scanned_modules != len(sys.modules)
        assert blas_thread_counts() == [1] * len(_counts())
        assert not threads._use_compiled  # not while the Python block is open
    finally:
        cm.__exit__(None, None, None)
    assert set(_counts()) == {2} and threads._depth == 0
    done = threading.Event()

    def later():
        with single_blas_thread():
            pass
        done.set()

    _import_a_new_module(monkeypatch)
    t = threading.Thread(target=later, daemon=True)
    t.start()
    assert done.wait(60), "the next guarded call did not return"
    assert set(_counts()) == {2}
