"""One logging setup for both command lines (``-v`` / ``-q``); loggers ``offline`` and ``stream``."""

from __future__ import annotations

import logging
import sys
from pathlib import Path


def setup_logging(verbosity: int) -> None:
    """``-q`` (-1): warnings and errors only; default (0): what the run does; ``-v`` (1+): details too."""
    level = logging.WARNING if verbosity < 0 else logging.INFO if verbosity == 0 else logging.DEBUG
    logging.basicConfig(level=level, format="%(message)s", stream=sys.stderr, force=True)


def add_verbosity(p) -> None:
    """``-v`` / ``-q`` on an argparse parser."""
    g = p.add_mutually_exclusive_group()
    g.add_argument(
        "-v",
        "--verbose",
        dest="verbosity",
        action="store_const",
        const=1,
        default=0,
        help="say more (default: what the run does)",
    )
    g.add_argument(
        "-q",
        "--quiet",
        dest="verbosity",
        action="store_const",
        const=-1,
        help="warnings and errors only, no status line",
    )


def program(module: str, script: str) -> str:
    """What a usage text calls the command: the console script's name when it was run as one (``anticipate-offline``),
    else ``python -m MODULE``."""
    return script if Path(sys.argv[0]).name == script else f"python -m {module}"
