"""Errors raised at the public entry points."""


class TakeError(ValueError):
    """A take cannot be read, written or analysed.

    The message is one line that names the file (when there is one) and what is wrong with it;
    the CLI prints it as it is and exits with status 2.
    """

    def __init__(self, source: str | None, what: str):
        self.source = source
        self.what = what
        super().__init__(f"{source}: {what}" if source else what)


EXTRAS = {"ezc3d": "c3d", "matplotlib": "plots", "dask": "batch", "distributed": "batch"}


def missing_extra(exc: ModuleNotFoundError) -> str | None:
    """The one line for a missing optional dependency (an extra of the package), or None for any other module."""
    extra = EXTRAS.get((exc.name or "").split(".")[0])
    if extra is None:
        return None
    return f"{exc.name} is not installed: pip install 'facial-anticipation[{extra}]'"
