"""How the command line reports a failure: one line `error: ...` on stderr, then the
exit status."""
import sys

import click


def fail(message, code=1):
    click.echo(f"error: {message}", err=True)
    sys.exit(code)
