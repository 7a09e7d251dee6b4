"""Signals while training: :class:`GracefulStop` turns the first SIGINT/SIGTERM into a stop
after the current batch (then a checkpoint), and only acknowledges any later one."""

from __future__ import annotations

import logging
import os
import signal
import threading

from torchrl.trainers import Trainer

__all__ = ["GracefulStop"]

log = logging.getLogger(__name__)


class GracefulStop:
    """SIGINT/SIGTERM while training: the first asks the Trainer to stop after the current
    batch (a checkpoint is then written); any later one, until the checkpoint is on disk, only
    says so, so a second Ctrl-C cannot break the write. Handlers are restored on exit.

    The handler itself never logs: it runs between two bytecodes of whatever the main thread
    was doing, a log handler's write included, and logging from there can re-enter that
    handler's stream ("reentrant call inside BufferedWriter"). It says so at once with one
    unbuffered write to stderr and keeps the message, which goes to the log at the next batch
    boundary (a ``post_steps`` op) or on exit, whichever comes first.

    Examples:
        >>> with GracefulStop(trainer) as stop:  # doctest: +SKIP
        ...     trainer.train()
        ...     save_checkpoint()
        >>> stop.signum  # None, or the first signal received  # doctest: +SKIP
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self, trainer: Trainer) -> None:
        self.trainer, self.signum, self._old = trainer, None, {}
        self.pending: list[str] = []

    def __call__(self, signum, frame) -> None:
        name = signal.Signals(signum).name
        if self.signum is None:
            self.signum = signum
            self.trainer.request_stop(f"received {name}")  # sets two attributes, logs nothing
            message = f"{name}: finishing the current batch, then writing a checkpoint"
        else:
            message = (f"{name} again: the checkpoint is being written, wait a moment (kill -9 would lose "
                       "everything since the last checkpoint)")
        self.pending.append(message)
        try:
            os.write(2, f"{message}\n".encode())  # no Python buffer, so nothing to re-enter
        except OSError:  # stderr closed: the log still gets it
            pass

    def flush(self) -> None:
        """Log the messages of the signals received since the last call (main thread only)."""
        while self.pending:
            log.warning(self.pending.pop(0))

    def __enter__(self) -> "GracefulStop":
        if threading.current_thread() is threading.main_thread():
            self._old = {s: signal.signal(s, self) for s in self.SIGNALS}
            if hasattr(self.trainer, "register_op"):
                self.trainer.register_op("post_steps", self.flush)
        return self

    def __exit__(self, *exc) -> None:
        for s, handler in self._old.items():
            signal.signal(s, handler)
        self.flush()
