"""Logging of a run with the standard :mod:`logging` module: stderr at the chosen level,
and a log file beside the result (``OUT.h5.log``, always INFO and above, appended).

Only the ``eqscan`` logger tree is configured; the numerical core does not log.
"""

from __future__ import annotations

import logging
import sys
from pathlib import Path

_FORMAT = "%(asctime)s %(levelname)s %(name)s: %(message)s"


def setup_logging(level: str, log_file: str | Path | None = None) -> logging.Logger:
    """Configure the ``eqscan`` logger: ``level`` on stderr, INFO into ``log_file``.

    Calling it again replaces the handlers it installed before (one run, one log file).
    """
    logger = close_logging()
    stream = logging.StreamHandler(sys.stderr)
    stream.setLevel(getattr(logging, level))
    stream.setFormatter(logging.Formatter("eqscan: %(levelname)s: %(message)s"))
    handlers = [stream]
    if log_file is not None:
        Path(log_file).parent.mkdir(parents=True, exist_ok=True)
        file = logging.FileHandler(log_file, encoding="utf-8")
        file.setLevel(min(logging.INFO, getattr(logging, level)))
        file.setFormatter(logging.Formatter(_FORMAT))
        handlers.append(file)
    for h in handlers:
        h._eqscan = True
        logger.addHandler(h)
    logger.setLevel(min(h.level for h in handlers))
    logger.propagate = False
    return logger


def close_logging() -> logging.Logger:
    """Remove and close the handlers :func:`setup_logging` installed on the ``eqscan``
    logger (the log file is released: an in-process run leaves no descriptor open)."""
    logger = logging.getLogger("eqscan")
    for h in [h for h in logger.handlers if getattr(h, "_eqscan", False)]:
        logger.removeHandler(h)
        h.close()
    return logger
