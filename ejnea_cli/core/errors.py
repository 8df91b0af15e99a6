"""The errors a user's input can cause; the command line prints each as one line."""


ECHO_CHARS = 80     # of a user's text repeated in an error line


def echo(text) -> str:
    """`text` as an error line repeats it: repr'd, cut to about ECHO_CHARS characters."""
    r = repr(text)
    if len(r) <= ECHO_CHARS:
        return r
    return f"{r[:ECHO_CHARS - 3]}... ({len(str(text))} characters)"


class SpecError(ValueError):
    """A bad input: names the file and the field."""

    def __init__(self, source, field, message):
        self.source, self.field, self.message = str(source), field, message
        super().__init__(f"{self.source}: {field}: {message}" if field else f"{self.source}: {message}")


class OutputError(ValueError):
    """A bad output path or format: names the path."""
