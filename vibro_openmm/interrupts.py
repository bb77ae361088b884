"""SIGINT and SIGTERM end a run at the next block boundary, never inside a block.

While a :class:`DeferredSignals` is entered (in the main thread), the first SIGINT (Ctrl-C) or
SIGTERM is only noted; the run's loop asks :attr:`DeferredSignals.received` after each block, writes
its checkpoint at that step boundary and raises :class:`~vibro_openmm.errors.RunInterrupted`. A
second signal acts at once (the default action: Ctrl-C raises KeyboardInterrupt, SIGTERM ends
the process) and leaves the last checkpoint as it was.
"""

import signal
import threading

#: The signals deferred to a block boundary.
SIGNALS = (signal.SIGINT, signal.SIGTERM)


class DeferredSignals:
    """Context manager that defers SIGINT and SIGTERM (a no-op outside the main thread)."""

    def __init__(self):
        self.received = None
        self._previous = {}

    def _note(self, signum, frame):
        self.received = signal.Signals(signum).name
        for sig, handler in self._previous.items():   # a second signal is not deferred
            signal.signal(sig, handler)

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            self._previous = {sig: signal.signal(sig, self._note) for sig in SIGNALS}
        return self

    def __exit__(self, *exc):
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous = {}
        return False
