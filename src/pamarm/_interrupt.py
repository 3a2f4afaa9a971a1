"""Ctrl-C and the polite stops kept out of the statements that must not be cut in the middle.

Python raises KeyboardInterrupt (and the sweep's and the rig run's stop handlers their own
exceptions) at whatever bytecode the main thread runs when the signal comes, whichever of the
process's threads the system handed the signal to. Some places in pamarm must not see it there:

* a fork (of a sweep's workers, of the simulated rig's process): cut in the middle, the pool did
  not know one of its workers, which then waited for work for ever (and the process for it at
  its exit); the fork's own callbacks swallowed the exception ("Exception ignored": the sweep
  ran on to its end); and the child, which starts with this process's handlers, could raise it
  before it set its own (a traceback and a broken pool);
* the main thread's calls into a pool (``submit``, waiting for results): raised while one of them
  held a lock of the pool's queues or futures, it left the lock held, and the pool's manager
  thread, and with it the sweep's shut-down, waited for it for ever;
* a progress bar's construction (tqdm's half-built bar printed a traceback when collected).

In a :class:`StopsDeferred` block such a signal is only recorded, and its handler is called where
the block checks for it and at the block's end. A process forked inside inherits the recording
handler, so it cannot raise there either until it sets its own handlers.
"""

from __future__ import annotations

import signal
import threading

#: the signals deferred: Ctrl-C, and the polite stops that sweeps and rig runs turn into a clean end
DEFERRED = frozenset({signal.SIGINT, signal.SIGTERM} | ({signal.SIGHUP} if hasattr(signal, "SIGHUP") else set()))


class StopsDeferred:
    """For a ``with`` block: each of SIGINT, SIGTERM and SIGHUP whose handler is a Python function
    (Ctrl-C's KeyboardInterrupt, the sweep command's SIGTERM, a rig run's stop signals) only
    records that it came; :meth:`check`, and the block's end, call that handler then, where
    nothing is half done. A signal with the system's default action, or ignored, is left as it
    is. Python runs signal handlers in the main thread only, so elsewhere the block changes
    nothing (and nothing is raised in that thread either)."""

    def __init__(self):
        self.signum: int | None = None
        self._previous: dict = {}

    def __enter__(self) -> "StopsDeferred":
        if threading.current_thread() is threading.main_thread():
            for signum in DEFERRED:
                handler = signal.getsignal(signum)
                if callable(handler):
                    self._previous[signum] = signal.signal(signum, self._record)
        return self

    def _record(self, signum, frame) -> None:
        if self.signum is None:
            self.signum = signum

    def _restore(self) -> dict:
        previous, self._previous = self._previous, {}
        for signum, handler in previous.items():
            signal.signal(signum, handler)
        return previous

    def check(self) -> None:
        """If a stop came, put the handlers back and call its own handler now (which raises)."""
        if self.signum is not None:
            self._take(self._restore())

    def _take(self, previous: dict) -> None:
        handler = previous.get(self.signum)
        if handler is not None:
            handler(self.signum, None)

    def __exit__(self, kind, value, tb) -> None:
        # the handlers first, then what came before: a stop between the two is raised by its own
        # handler, and none is lost
        previous = self._restore()
        if kind is None and self.signum is not None:
            self._take(previous)
