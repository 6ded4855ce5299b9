"""``python -m offline`` (one take) and ``python -m offline batch`` (many, on a Dask cluster)."""

import sys

if __name__ == "__main__":
    if sys.argv[1:2] == ["batch"]:
        from offline.batch import main as batch

        sys.exit(batch(sys.argv[2:]))
    from offline.cli import main

    sys.exit(main())
