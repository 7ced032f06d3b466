"""Close files cleanly on SIGINT and SIGTERM: the one signal helper of ``isph-twin run``, the
tools and the ROS node (whose rclpy signal handling is switched off, so that this one ends the
spin loop).

    with GracefulExit() as g:
        rec = g.add(record.Recorder(out, 'run'))          # anything with close(), or a callable
        lg = g.add(RerunLogger(path='run.rrd'))
        while not g.requested:
            step()
    sys.exit(g.exit_code)                                 # 128 + signal number, 0 without one

The first signal only sets :attr:`requested` (the loop finishes its step and leaves) and tells
``echo`` (if given); a second one raises SystemExit(128 + signal) at once, or KeyboardInterrupt
with ``interrupt=True``. Called, the object returns the first signal's name or None, so it can
be the ``stop`` of :func:`isph_twin.offline.runner.run_case`. Either way, leaving the ``with``
block closes what was added, in reverse order, each once, even when a closer fails (the failure
is logged); the previous signal handlers are put back. Handlers can be installed from the main
thread only (Python's rule); in another thread the block still closes on exit but does not
catch signals.
"""

import logging
import signal
import threading

log = logging.getLogger(__name__)


class GracefulExit:
    """See the module docstring. ``signals``: which to catch (default SIGINT, SIGTERM)."""

    def __init__(self, signals=(signal.SIGINT, signal.SIGTERM), echo=None, interrupt=False):
        self.signals = tuple(signals)
        self.requested = False
        self.signum = None
        self._echo = echo
        self._interrupt = bool(interrupt)
        self._closers = []
        self._old = {}

    def __call__(self):
        return None if self.signum is None else signal.Signals(self.signum).name

    def add(self, obj):
        """Close ``obj`` (its ``close()``, or call it) when the block ends; returns ``obj``."""
        if not callable(obj) and not callable(getattr(obj, 'close', None)):
            raise TypeError(f'{obj!r} has no close() and is not callable')
        self._closers.append(obj)
        return obj

    def _handler(self, signum, frame):
        if self.requested:
            if self._interrupt:
                raise KeyboardInterrupt
            raise SystemExit(128 + signum)
        self.requested = True
        self.signum = signum
        if self._echo is not None:
            self._echo(f'{signal.Signals(signum).name}: stopping after the current step and '
                       f'closing the outputs (send it again to abort)')

    @property
    def exit_code(self):
        return 0 if self.signum is None else 128 + int(self.signum)

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for s in self.signals:
                self._old[s] = signal.signal(s, self._handler)
        return self

    def close(self):
        """Run the closers (reverse order, each once)."""
        while self._closers:
            obj = self._closers.pop()
            try:
                fn = obj if callable(obj) and not hasattr(obj, 'close') else obj.close
                fn()
            except Exception:
                log.exception(f'closing {obj!r} failed')

    def __exit__(self, *exc):
        try:
            self.close()
        finally:
            for s, old in self._old.items():
                signal.signal(s, old)
            self._old = {}
        return False
