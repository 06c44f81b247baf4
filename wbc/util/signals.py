"""How the ``wbc`` command stops: SIGINT, SIGTERM and SIGHUP all end a run the same way.

The first of these signals raises :class:`KeyboardInterrupt` in the main thread (through the SIGINT
handler in force, so that :class:`wbc.logs.recorder.Recorder` can defer it for the microseconds in
which its buffers are inconsistent); the run stops, its recording is finalized and the command
prints one line and exits with 128 + the signal number. Every later signal is ignored, so that a
burst of Ctrl-C (or a SIGTERM after a SIGINT) cannot interrupt the finalization or the clean-up.

:func:`install_for_cli` is the first statement of ``wbc/__init__.py``, which the console
script (``wbc.cli:main``) and ``python -m wbc`` import first; this module imports nothing but
:mod:`os`, :mod:`signal` and :mod:`sys`, so the handlers are in place before anything else of
wbc, NumPy or Pinocchio loads. It does something only when this process is the ``wbc`` command
(``wbc …`` or ``python -m wbc …``): a library user's signal handlers are never touched. Then a
signal during start-up (while Pinocchio loads) also ends with one line and 128 + the signal
number instead of a traceback. What comes before (the interpreter's own start-up and ``site``)
is out of the package's reach: a signal there gets the interpreter's default behaviour
(``docs/reliability.md`` measures that window). A signal the parent process set to be ignored
(``nohup`` for SIGHUP, a non-interactive shell's ``&`` for SIGINT) stays ignored.
"""

from __future__ import annotations

import os
import signal
import sys

__all__ = ["install_for_cli", "install_handlers", "is_cli_process", "received_signal", "signal_message"]

STOP_SIGNALS = tuple(getattr(signal, n) for n in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, n))

_received: int | None = None
_installed = False


def received_signal() -> int | None:
    """The first stop signal received by this process, or None."""
    return _received


def signal_message(signum: int | None) -> str:
    """The one line the command prints when a signal stopped it."""
    if signum is None or signum == signal.SIGINT:
        return "wbc: interrupted"
    return f"wbc: stopped by {signal.Signals(signum).name}"


def _later(signum: int, frame: object) -> None:
    """Signals after the first: already stopping, nothing more to do."""


def _first(signum: int, frame: object) -> None:
    global _received
    if _received is None:
        _received = signum
    for s in STOP_SIGNALS:
        try:
            signal.signal(s, _later)
        except (ValueError, OSError):
            pass
    raise KeyboardInterrupt


def _other(signum: int, frame: object) -> None:
    """SIGTERM / SIGHUP: handled as the SIGINT handler in force would handle a SIGINT."""
    global _received
    if _received is None:
        _received = signum
    handler = signal.getsignal(signal.SIGINT)
    if callable(handler):
        handler(signal.SIGINT, frame)
    else:
        _first(signum, frame)


def _startup_excepthook(exc_type: type[BaseException], exc: BaseException, tb: object) -> None:
    """A stop signal before the command's own handling (while the modules load): one line, and
    exit 128 + the signal number, as the command exits once running (the interpreter would exit
    by re-raising SIGINT: status -2 whatever the signal was)."""
    interrupted = issubclass(exc_type, KeyboardInterrupt) or (
        # a compiled module's initialisation interrupted by the signal: its ImportError carries it
        _received is not None and issubclass(exc_type, ImportError) and _caused_by_interrupt(exc)
    )
    if interrupted:
        try:
            print(signal_message(_received), file=sys.stderr, flush=True)
        except (OSError, ValueError):
            pass
        if _received is not None:  # nothing is open yet: no recording, no output file
            try:
                sys.stdout.flush()
            except (OSError, ValueError, AttributeError):
                pass
            os._exit(128 + int(_received))
        return
    sys.__excepthook__(exc_type, exc, tb)


def _caused_by_interrupt(exc: BaseException) -> bool:
    """Whether a KeyboardInterrupt is in ``exc``'s chain of causes and contexts."""
    seen = 0
    while exc is not None and seen < 50:
        if isinstance(exc, KeyboardInterrupt):
            return True
        exc, seen = exc.__cause__ or exc.__context__, seen + 1
    return False


def install_handlers() -> None:
    """SIGINT, SIGTERM and SIGHUP handled as described in the module docstring (main thread
    only; idempotent)."""
    global _installed
    if _installed:
        return
    try:  # (signal.signal raises ValueError outside the main thread: nothing is installed)
        for s in STOP_SIGNALS:
            if signal.getsignal(s) == signal.SIG_IGN:
                continue  # ignored by whoever started us (nohup, a shell's background job): kept
            signal.signal(s, _first if s == signal.SIGINT else _other)
    except (ValueError, OSError):
        return
    _installed = True


def is_cli_process() -> bool:
    """Whether this interpreter was started as the ``wbc`` command."""
    argv = list(getattr(sys, "orig_argv", []) or [])
    if "-m" in argv[:-1]:
        mod = argv[argv.index("-m") + 1]
        return mod == "wbc" or mod.startswith("wbc.")
    return bool(sys.argv) and os.path.basename(sys.argv[0]) in ("wbc", "wbc.exe")


def _unraisable_hook(unraisable) -> None:
    """A stop signal's KeyboardInterrupt raised where Python cannot propagate it (a weakref
    callback of the import machinery, a ``__del__``) would be printed as "Exception ignored" and
    lost — and with it the stop, every later signal being ignored. It is delivered again instead:
    the SIGINT handler re-armed if need be and the signal raised, so that it arrives at the next
    instruction of the main thread, outside that callback."""
    if _received is not None and issubclass(unraisable.exc_type, KeyboardInterrupt):
        try:
            if signal.getsignal(signal.SIGINT) is _later:
                signal.signal(signal.SIGINT, _first)
            signal.raise_signal(signal.SIGINT)
            return
        except (ValueError, OSError):
            pass
    sys.__unraisablehook__(unraisable)


def install_for_cli() -> None:
    """In the ``wbc`` command only: the stop handlers, and one line instead of a traceback for a
    Ctrl-C that arrives before the command's own error handling is in place. The hooks go in
    first, so that a signal the moment the handlers are in place already finds them."""
    if not is_cli_process():
        return
    if sys.excepthook is sys.__excepthook__:
        sys.excepthook = _startup_excepthook
    if sys.unraisablehook is sys.__unraisablehook__:
        sys.unraisablehook = _unraisable_hook
    install_handlers()
