"""How a run is stopped from outside: Ctrl-C (SIGINT), SIGTERM (`kill`, a service manager,
a batch scheduler) and SIGHUP (the terminal went away) end it the same way.  Each raises
`Stop` (a KeyboardInterrupt) in the main thread, so that whatever is being written is
removed on the way out; the command then says so in one line and exits with 128 + the
signal's number, as a process that the signal killed would.

A signal that was ignored when the command started (`nohup` ignores SIGHUP) stays
ignored.  SIGKILL cannot be caught: it can leave a temporary `.NAME.PID.XXXXXXXX.part`
file beside an output, which the next run of the same output removes."""
from __future__ import annotations

import signal
import threading

STOP_SIGNALS = tuple(getattr(signal, name) for name in ("SIGINT", "SIGTERM", "SIGHUP")
                     if hasattr(signal, name))


class Stop(KeyboardInterrupt):
    """A stop signal arrived (`signum`)."""

    def __init__(self, signum=signal.SIGINT):
        super().__init__(signum)
        self.signum = signum


def signal_of(exc) -> int:
    """The signal that a KeyboardInterrupt stands for (a plain one: SIGINT)."""
    for e in (exc, getattr(exc, "__cause__", None), getattr(exc, "__context__", None)):
        if isinstance(e, Stop):
            return e.signum
    return getattr(exc, "signum", signal.SIGINT)


def status(signum) -> int:
    """The exit status of a run that `signum` stopped."""
    return 128 + int(signum)


def what(signum) -> str:
    """'interrupted' (Ctrl-C), or the signal's name."""
    if signum == signal.SIGINT:
        return "interrupted"
    return f"stopped by {signal.Signals(signum).name}"


def _raise(signum, frame):
    raise Stop(signum)


def install():
    """SIGTERM and SIGHUP raise `Stop` like Ctrl-C raises KeyboardInterrupt (in the main
    thread only, where Python runs signal handlers; not where they are ignored)."""
    if threading.current_thread() is not threading.main_thread():
        return
    for s in STOP_SIGNALS:
        if s != signal.SIGINT and signal.getsignal(s) == signal.SIG_DFL:
            signal.signal(s, _raise)
