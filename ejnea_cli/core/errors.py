"""The errors a user's input can cause; the command line prints each as one line."""


class SpecError(ValueError):
    """A bad input: names the file and the field."""

    def __init__(self, source, field, message):
        self.source, self.field, self.message = str(source), field, message
        super().__init__(f"{self.source}: {field}: {message}" if field else f"{self.source}: {message}")


class OutputError(ValueError):
    """A bad output path or format: names the path."""
