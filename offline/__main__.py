"""``python -m offline``."""

import sys

from offline.cli import main

sys.exit(main())
