"""The `ejnea` command line.  Bad input gives one line `error: ...` and a non-zero exit."""
from __future__ import annotations

import functools
import sys

import click

from . import __version__


def _fail(message, code=1):
    click.echo(f"error: {message}", err=True)
    sys.exit(code)


def reports_errors(fn):
    """Turn input and output errors into one line on stderr and exit status 1."""
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        from .outputs import OutputError
        from .specs import SpecError
        try:
            return fn(*args, **kwargs)
        except (SpecError, OutputError) as e:
            _fail(e)
        except KeyboardInterrupt:
            _fail("interrupted; no output written", 130)
        except OSError as e:
            _fail(f"{e.filename or ''}: {e.strerror or e}".lstrip(": "))
    return wrapper


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="ejnea")
def main():
    """Exact feedforward torques and feedback linearization for robots with elastic joints
    (the Elastic Joints Newton-Euler Algorithm, Buondonno & De Luca, IROS 2015)."""


@main.command()
@click.argument("robot")
@click.argument("trajectory")
@click.option("-o", "--output", required=True, metavar="OUT.csv|OUT.mcap",
              help="Result file; the format comes from the extension unless --format is given.")
@click.option("--format", "fmt", type=click.Choice(["csv", "mcap"], case_sensitive=False),
              help="Output format (default: from the extension).")
@reports_errors
def feedforward(robot, trajectory, output, fmt):
    """Nominal motor torque tau_d, motor positions, deflections and the rigid-vs-elastic
    torque difference of ROBOT along TRAJECTORY (both YAML specs)."""
    from .nominal import Summary, feedforward_chunks
    from .outputs import output_format, write_result
    from .specs import check_pair, load_robot, load_trajectory

    fmt = output_format(output, fmt)
    rob, traj = load_robot(robot), load_trajectory(trajectory)
    check_pair(rob, traj)
    summary = Summary(rob)
    write_result(output, fmt, summary.watch(feedforward_chunks(rob, traj)), rob, traj,
                 attachments=(robot, trajectory))
    click.echo(f"wrote {output}: {summary.line()}")


@main.command()
@click.argument("files", nargs=-1, required=True)
@reports_errors
def validate(files):
    """Check robot and trajectory specs; print a one-line summary of each."""
    from .specs import SpecError, load_any

    failed = 0
    for path in files:
        try:
            click.echo(describe(load_any(path), path))
        except SpecError as e:
            click.echo(f"error: {e}", err=True)
            failed += 1
    if failed:
        sys.exit(1)


def describe(spec, path) -> str:
    from .model import Robot

    if isinstance(spec, Robot):
        n_p = int(spec.prismatic.sum())
        kinds = f"{spec.N - n_p} revolute" + (f", {n_p} prismatic" if n_p else "")
        return (f"{path}: ok: robot '{spec.name}', {spec.N} joints ({kinds}), "
                f"total mass {spec.mass.sum():.4g} kg")
    t0, t1 = spec.times[0], spec.times[-1]
    segs = len(spec.times) - 1
    return (f"{path}: ok: trajectory '{spec.name}', {spec.N} joints, {segs} segment"
            f"{'s' if segs > 1 else ''}, t = {t0:g}..{t1:g} s, {spec.num_samples} samples "
            f"every {spec.sample_time:g} s, unit {spec.unit}")


if __name__ == "__main__":  # pragma: no cover
    main()
