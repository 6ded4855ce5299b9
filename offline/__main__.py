"""``python -m offline`` (one take) and ``python -m offline batch`` (many, on a Dask cluster)."""

import sys

if __name__ == "__main__":
    from offline.cli import main

    sys.exit(main())
