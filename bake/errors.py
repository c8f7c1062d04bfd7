"""The project's own error types. The CLI turns each into one line, `error: <file>: <what>`."""


class BakeError(Exception):
    """A user-facing error: bad input, bad settings, an output that cannot be written.

    `where` is the file (or config key) the problem belongs to; `what` says what is wrong and,
    where it helps, what was expected.
    """

    def __init__(self, where, what=None):
        if what is None:
            where, what = None, where
        self.where = None if where is None else str(where)
        self.what = what
        super().__init__(self.line())

    def line(self):
        return f"{self.where}: {self.what}" if self.where else self.what


class InputError(BakeError):
    """An input file that cannot be read, or whose contents are not what was expected."""


class NonFiniteError(InputError):
    """Pixels that are NaN, infinite or negative under the `error` policy."""


class FormatError(BakeError):
    """An output format that cannot hold the data (range, size, channel count)."""


class ConfigError(BakeError):
    """A setting or config key that is missing, misspelt or out of range."""
