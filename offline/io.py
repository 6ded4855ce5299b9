"""The old home of the take readers and writers, now the package `offline.formats`: re-exports only.

Kept only for ``stream/report.py``, a file still being written in another change, which imports
`atomic_output` and `write_take` from here; import from `offline.formats` instead, and delete this module once
nothing imports it.
"""

from offline.formats import atomic_output, read_take, write_take

__all__ = ["atomic_output", "read_take", "write_take"]
