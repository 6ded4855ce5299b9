"""``python -m offline`` (one take, ``offline.cli``) and ``python -m offline batch`` (many, on a Dask cluster,
``offline.batch``); also the console script ``anticipate-offline``."""

from __future__ import annotations

import sys


def main(argv: list[str] | None = None) -> int:
    """Dispatch: ``batch ...`` to the batch command line, anything else to the one-take command line."""
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["batch"]:
        from offline.batch import main as batch

        return batch(argv[1:])
    from offline.cli import main as one_take

    return one_take(argv)


if __name__ == "__main__":
    sys.exit(main())
