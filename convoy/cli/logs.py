"""One log format for every long-running command (the launcher prefixes each line with the process)."""

from __future__ import annotations

import logging
import sys

from convoy.settings import ConfigError


def setup_logging(level: str) -> None:
    """Log to stderr at ``level`` (a logging level name); an unknown name is a ConfigError."""
    value = logging.getLevelName(level.upper())
    if not isinstance(value, int):
        raise ConfigError(f"--log-level must be DEBUG, INFO, WARNING or ERROR, got {level!r}")
    logging.basicConfig(level=value, stream=sys.stderr, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
