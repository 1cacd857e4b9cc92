"""SIGINT and SIGTERM as an orderly stop for the long commands (``run``, ``replay``,
``campaign``): the first signal asks the work to end and write what it has (exit 130 or
143), a second stops at once (docs/command_line.md)."""
from __future__ import annotations

import signal
import sys
import threading
from types import FrameType

SIGNALS = (signal.SIGINT, signal.SIGTERM)


def exit_status(signum: int) -> int:
    """The exit status of a command stopped by ``signum`` (130 for SIGINT, 143 for SIGTERM)."""
    return 128 + signum


class Interrupted(Exception):
    """The work ended early because a stop was requested (the first signal)."""

    def __init__(self, signum: int):
        super().__init__(f'stopped by {signal.Signals(signum).name}')
        self.signum = signum
        self.exit_status = exit_status(signum)


class StopNow(BaseException):
    """A second signal: stop at once (a BaseException, like KeyboardInterrupt)."""

    def __init__(self, signum: int):
        super().__init__(f'stopped at once by a second {signal.Signals(signum).name}')
        self.exit_status = exit_status(signum)


class OrderlyStop:
    """The signal handlers of one orderly-stop scope; see the module docstring."""

    def __init__(self, what: str = 'ivhm'):
        self.what = what
        self.signum: int | None = None
        self._requested = threading.Event()
        self._previous: dict[int, object] = {}

    def __enter__(self) -> OrderlyStop:
        for signum in SIGNALS:
            self._previous[signum] = signal.signal(signum, self._handle)
        return self

    def __exit__(self, *exc_info: object) -> None:
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        name = signal.Signals(signum).name
        if self.signum is not None:
            print(f'{self.what}: second {name}: stopping at once', file=sys.stderr, flush=True)
            raise StopNow(signum)
        self.signum = signum
        self._requested.set()
        print(f'{self.what}: {name}: stopping, writing what was done (again to stop at once)',
              file=sys.stderr, flush=True)

    @property
    def requested(self) -> bool:
        """Whether a stop was requested."""
        return self.signum is not None

    @property
    def exit_status(self) -> int:
        """The exit status the command should end with: 0 if no stop was requested."""
        return exit_status(self.signum) if self.signum is not None else 0

    def check(self) -> None:
        """Raise :class:`Interrupted` if a stop was requested."""
        if self.signum is not None:
            raise Interrupted(self.signum)

    def sleep(self, seconds: float) -> bool:
        """Wait ``seconds``, or less if a stop is requested meanwhile; returns whether one was."""
        return self._requested.wait(seconds)
