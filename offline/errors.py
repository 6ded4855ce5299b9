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
