"""How the command line reports a failure: one line `error: ...` on stderr, then the
exit status."""
import sys

import click


def fail(message, code=1):
    try:
        click.echo(f"error: {message}", err=True)
    except OSError:          # stderr is gone (a hung-up terminal, a closed pipe)
        pass
    sys.exit(code)
