"""The package logger, ``ucfas_mav``: where a handler is attached for a while.

Every module logs to its own ``logging.getLogger(__name__)``; its records reach the
package logger. Library code never configures the root logger: the command line attaches
its terminal handler here, a flight session the recorder's (:class:`AttachedHandler`),
each for as long as it runs, so two sessions in one process do not see each other's
handlers. The package has a ``NullHandler`` (``ucfas_mav/__init__.py``): with nothing
attached a warning goes nowhere instead of to logging's last-resort stderr handler.
"""

from __future__ import annotations

import contextlib
import logging

#: The name of the package logger, the parent of every module logger of the project.
PACKAGE_LOGGER = "ucfas_mav"


class GuardedHandler(logging.Handler):
    """A handler whose failures never reach the logging call (the control loop): what
    :meth:`write` raises goes to ``handleError``, which reports it on stderr as logging does
    and, if even that fails (stderr closed), drops it. Subclasses implement :meth:`write`."""

    def emit(self, record: logging.LogRecord) -> None:
        try:
            self.write(record)
        except Exception:
            self.handleError(record)

    def write(self, record: logging.LogRecord) -> None:
        """Put ``record`` out (may raise)."""
        raise NotImplementedError

    def handleError(self, record: logging.LogRecord) -> None:  # noqa: N802 - logging's name
        # logging's own report only survives an OSError of stderr; a closed one raises ValueError
        with contextlib.suppress(Exception):
            super().handleError(record)


class AttachedHandler:
    """``handler`` on the package logger until :meth:`detach`, the logger meanwhile enabled
    down to ``level`` (lowered to it if it was higher, restored on detach).

    Attachments nest: detach them in the reverse order.
    """

    __slots__ = ("_handler", "_logger", "_restore_level")

    def __init__(self, handler: logging.Handler, level: int = logging.INFO) -> None:
        logger = logging.getLogger(PACKAGE_LOGGER)
        self._logger = logger
        self._handler: logging.Handler | None = handler
        self._restore_level: int | None = None
        if logger.getEffectiveLevel() > level:
            self._restore_level = logger.level
            logger.setLevel(level)
        logger.addHandler(handler)

    @property
    def handler(self) -> logging.Handler | None:
        """The attached handler (None once detached)."""
        return self._handler

    def detach(self) -> None:
        """Remove the handler and restore the logger's level (idempotent)."""
        if self._handler is None:
            return
        self._logger.removeHandler(self._handler)
        self._handler = None
        if self._restore_level is not None:
            self._logger.setLevel(self._restore_level)
            self._restore_level = None

    def __enter__(self) -> AttachedHandler:
        return self

    def __exit__(self, *exc: object) -> None:
        self.detach()
