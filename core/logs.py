"""A logging handler that keeps messages: the warnings of an evaluated episode, the fallbacks of a soak."""

from __future__ import annotations

import logging
from typing import Callable


class MessageLog(logging.Handler):
    """Keeps the message of every record at ``level`` or above that ``keep`` accepts (all by default)."""

    def __init__(self, level: int = logging.WARNING, keep: Callable[[str], bool] | None = None) -> None:
        super().__init__(level)
        self.lines: list[str] = []
        self.keep = keep

    def emit(self, record: logging.LogRecord) -> None:
        message = record.getMessage()
        if self.keep is None or self.keep(message):
            self.lines.append(message)
