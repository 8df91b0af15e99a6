"""The `ejnea` command line.  Bad input gives one line `error: ...` and a non-zero exit.

Only plotting is imported when it is used (it loads matplotlib, a third of a second), so
`ejnea --help` and a feedforward without figures start fast."""
from __future__ import annotations

import functools
import json
import os
import sys

import click
import numpy as np

from ..core.control import Gains, run
from ..core.errors import OutputError, SpecError
from ..core.model import Robot
from ..core.nominal import check_pair
from ..core.registry import (CONNECT_TIMEOUT, FIGURE_FORMATS, MAX_STEP, POLES, PROFILES,
                             RESULT_FORMATS, TRACK, VERSION)
from ..io.results import output_format, output_target
from ..io.specs import load_any, load_gains, load_robot, load_trajectory
from .batch import (Interrupted, job_format, load_manifest, plan, run_batch, summary_table,
                    write_summary)
from .pipeline import feedforward_to_file, write_result


def _fail(message, code=1):
    click.echo(f"error: {message}", err=True)
    sys.exit(code)


def reports_errors(fn):
    """Turn input and output errors into one line on stderr and exit status 1."""
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except (SpecError, OutputError) as e:
            _fail(e)
        except KeyboardInterrupt:
            _fail("interrupted; no output written", 130)
        except OSError as e:
            _fail(f"{e.filename or ''}: {e.strerror or e}".lstrip(": "))
        except (click.ClickException, click.exceptions.Exit, click.Abort):
            raise
        except Exception as e:  # a bug: still one line (EJNEA_DEBUG=1 shows the traceback)
            if os.environ.get("EJNEA_DEBUG"):
                raise
            _fail(f"internal error: {type(e).__name__}: {e}")
    return wrapper


class OneLineErrors(click.Group):
    """Usage errors, too, as one line `error: ...` (exit status 2, as click uses)."""

    def main(self, args=None, prog_name=None, complete_var=None, standalone_mode=True, **extra):
        try:
            rv = super().main(args=args, prog_name=prog_name, complete_var=complete_var,
                              standalone_mode=False, **extra)
        except click.UsageError as e:
            cmd = e.ctx.command_path if e.ctx else "ejnea"
            _fail(f"{e.format_message()} (see '{cmd} --help')", e.exit_code)
        except click.ClickException as e:
            _fail(e.format_message(), e.exit_code)
        except click.Abort:
            _fail("interrupted", 130)
        sys.exit(rv if isinstance(rv, int) else 0)


@click.group(cls=OneLineErrors, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(VERSION, prog_name="ejnea")
def main():
    """Exact feedforward torques and feedback linearization for robots with elastic joints
    (the Elastic Joints Newton-Euler Algorithm, Buondonno & De Luca, IROS 2015)."""


@main.command()
@click.argument("robot")
@click.argument("trajectory")
@click.option("-o", "--output", required=True, metavar="OUT.csv|OUT.mcap|DIR/",
              help="Result file; the format comes from the extension unless --format is given. "
                   "DIR/ (ending in '/') with --profile ros2: a rosbag2 bag directory.")
@click.option("--format", "fmt", type=click.Choice(RESULT_FORMATS, case_sensitive=False),
              help="Output format (default: from the extension).")
@click.option("--profile", type=click.Choice(PROFILES, case_sensitive=False),
              help="MCAP profile: 'default' (a JSON channel of every quantity and "
                   "/ejnea/joint_states) or 'ros2' (only standard ROS 2 messages in CDR, for "
                   "ros2 bag play and rosbags); default 'default'.")
@click.option("--plot", "plot_to", metavar="DIR|FILE.pdf",
              help="Also draw the seed's Figs. 1-5 of the result: PNG files in DIR, or the "
                   "pages of one FILE.pdf.")
@reports_errors
def feedforward(robot, trajectory, output, fmt, profile, plot_to):
    """Nominal motor torque tau_d, motor positions, deflections and the rigid-vs-elastic
    torque difference of ROBOT along TRAJECTORY (both YAML specs)."""
    target = output_target(output, fmt, profile)
    rob, traj = load_robot(robot), load_trajectory(trajectory)
    summary = feedforward_to_file(rob, traj, output, target.fmt, (robot, trajectory), plot_to,
                                  profile=target.profile)
    click.echo(f"wrote {output}: {summary.line()}")
    if plot_to:
        click.echo(_wrote_figures(summary.figures, plot_to))


@main.command()
@click.argument("result")
@click.option("-o", "--output", required=True, metavar="DIR|FILE.pdf",
              help="A directory (created if missing) for one file per figure, or FILE.pdf "
                   "for all figures as pages of one PDF (FILE.png/.svg with one --figure).")
@click.option("--format", "fmt", type=click.Choice(FIGURE_FORMATS, case_sensitive=False),
              help="Figure file format in DIR (default png).")
@click.option("--figure", "which", type=click.IntRange(1, 5), multiple=True, metavar="K",
              help="Draw only figure K (1-5 of a feedforward result, 1-4 of a tracking "
                   "result); repeat for several.")
@click.option("--robot", metavar="ROBOT.yaml",
              help="Robot spec giving joint names and types (CSV results have none: "
                   "'joint i', revolute).")
@reports_errors
def plot(result, output, fmt, which, robot):
    """Draw the figures of a RESULT.csv|RESULT.mcap (or a bag directory of `feedforward
    --profile ros2`).

    A result of `ejnea feedforward` gets the seed paper's five figures: 1 positions q_d,
    2 velocities q_d', 3 deflections phi_d = theta_m,d - q_d, 4 motor torques tau_d,
    5 tau_d - tau_r,d.  A tracking result of `ejnea track` or `ejnea simulate` gets four:
    1 tracking error e = q_d - q, 2 |e| on a log scale, 3 motor torques tau, 4 link
    positions q over q_d.  Revolute joints in deg, deg/s, N m, prismatic joints in m,
    m/s, N on a right axis."""
    from ..io import plot as plotting

    plotting.target(output, fmt, len(set(which)) or len(plotting.ALL))   # check before reading
    rob = load_robot(robot) if robot else None
    t, series, meta = plotting.load(result, rob)
    which = plotting.select(meta["kind"], which, result)   # K in range for the file's kind
    plotting.target(output, fmt, len(which))
    written = plotting.save(plotting.figures(t, series, meta, which), output, fmt)
    click.echo(_wrote_figures(written, output))


def _wrote_figures(paths, output) -> str:
    if len(paths) == 1:
        return f"wrote {paths[0]}"
    return f"wrote {len(paths)} figures to {output}: " + ", ".join(p.name for p in paths)


@main.command()
@click.argument("files", nargs=-1, required=True)
@reports_errors
def validate(files):
    """Check robot and trajectory specs; print a one-line summary of each."""
    failed = 0
    for path in files:
        try:
            click.echo(describe(load_any(path), path))
        except SpecError as e:
            click.echo(f"error: {e}", err=True)
            failed += 1
        except Exception as e:  # a bug: one line for this file, then the others
            click.echo(f"error: {path}: internal error: {type(e).__name__}: {e}", err=True)
            failed += 1
    if failed:
        sys.exit(1)


def describe(spec, path) -> str:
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


@main.command()
@click.argument("manifest", required=False)
@click.option("--robot", "robot", metavar="ROBOT.yaml",
              help="Shorthand: run this robot along every TRAJ given as arguments.")
@click.argument("trajectories", nargs=-1)
@click.option("-o", "--output-dir", metavar="DIR", help="Output directory (shorthand form).")
@click.option("--format", "fmt", type=click.Choice(RESULT_FORMATS, case_sensitive=False),
              help="Output format (shorthand form; default csv, or mcap with --profile ros2).")
@click.option("--profile", type=click.Choice(PROFILES, case_sensitive=False),
              help="MCAP profile of every output (shorthand form; see `feedforward`).")
@click.option("-j", "--jobs", "workers", type=click.IntRange(min=1), metavar="N",
              help="Parallel workers (default: the machine's cores).")
@click.option("--scheduler", metavar="ADDRESS",
              help="Run the jobs on the Dask distributed cluster whose scheduler is at ADDRESS "
                   "(e.g. tcp://host:8786; needs the 'dask' extra; the workers must see the "
                   "same files).")
@click.option("--connect-timeout", type=click.FloatRange(min=0, min_open=True),
              default=CONNECT_TIMEOUT,
              show_default=True, metavar="SECONDS", help="How long to try to reach --scheduler.")
@click.option("--skip-existing", is_flag=True,
              help="Skip jobs whose output file exists (resumes an interrupted batch).")
@click.option("--plot", "plot", is_flag=True, help="Also draw each job's figures into DIR/<job>/.")
@reports_errors
def batch(manifest, robot, trajectories, output_dir, fmt, profile, workers, scheduler,
          connect_timeout, skip_existing, plot):
    """Run many feedforward jobs: MANIFEST.yaml, or --robot R.yaml TRAJ.yaml... -o DIR.

    Writes DIR/<robot stem>__<trajectory stem>.<format> per job (the bytes `ejnea
    feedforward` writes) and DIR/summary.csv; a failed job is a row of the summary, and
    the exit status is 1 if any job failed (130 on Ctrl-C)."""
    if robot:
        trajs = ((manifest,) if manifest else ()) + trajectories
        if not trajs or not output_dir:
            raise click.UsageError("the shorthand form needs --robot R.yaml TRAJ.yaml... -o DIR")
        if os.path.exists(output_dir) and not os.path.isdir(output_dir):
            raise OutputError(f"{output_dir}: exists and is not a directory")
        fmt, profile = job_format(fmt, profile, "--profile", "command line")
        job_set = plan([(robot, t) for t in trajs], output_dir, fmt, plot, "command line",
                       profile)
    else:
        if not manifest or trajectories or output_dir or fmt or profile:
            raise click.UsageError("give MANIFEST.yaml (which sets output_dir, format and "
                                   "profile), or --robot R.yaml TRAJ.yaml... -o DIR "
                                   "[--format F] [--profile P]")
        job_set = load_manifest(manifest, plot)
    out = job_set.output_dir
    if out.exists() and not out.is_dir():
        raise OutputError(f"{out}: exists and is not a directory")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise OutputError(f"{out}: cannot create the output directory: {e.strerror or e}") from None

    bar = None
    if sys.stderr.isatty():
        bar = click.progressbar(length=len(job_set.jobs), label="jobs", file=sys.stderr)
        bar.__enter__()

    def progress(r, done, total):
        if bar is not None:
            bar.update(1)
        else:
            click.echo(f"[{done}/{total}] {r.status} {r.job}" + (f": {r.error}" if r.error else ""),
                       err=True)

    stopped = None
    try:
        results = run_batch(job_set, workers, scheduler, skip_existing, progress,
                            connect_timeout)
    except Interrupted as e:
        stopped = e
    finally:
        if bar is not None:
            bar.__exit__(None, None, None)
    if stopped is not None:
        _fail(f"interrupted after {stopped.done} of {stopped.total} jobs; their outputs are "
              "complete and nothing half-written is left (rerun with --skip-existing to "
              "resume)", 130)
    write_summary(out / "summary.csv", results)
    click.echo(summary_table(results))
    failed = [r for r in results if r.status == "failed"]
    click.echo(f"{len(results) - len(failed)} of {len(results)} jobs succeeded; "
               f"summary in {out / 'summary.csv'}")
    if failed:
        for r in failed:
            click.echo(f"error: job {r.job} failed: {r.error}", err=True)
        sys.exit(1)


def _tracking_inputs(robot, trajectory, plant):
    rob, traj = load_robot(robot), load_trajectory(trajectory)
    check_pair(rob, traj)
    plant_rob = rob
    if plant:
        plant_rob = load_robot(plant)
        if plant_rob.N != rob.N:
            raise click.UsageError(f"--plant {plant}: has {plant_rob.N} joints but {robot} has {rob.N}")
    return rob, traj, plant_rob


def _check_step(max_step, period):
    """A positive RK4 step, and at most a million of them per sample (or control) period."""
    if not max_step > 0:
        raise click.BadParameter(f"must be > 0, got {max_step:g}", param_hint="--max-step")
    if period / max_step > 1e6:
        raise click.BadParameter(f"{max_step:g} s gives more than 1e6 RK4 steps per "
                                 f"{period:g} s period", param_hint="--max-step")


def _write_tracking(output, fmt, res, rob, traj, inputs, extra):
    write_result(output, fmt, [res], rob, traj, inputs, TRACK, extra)


_TRACK_COMMON = [
    click.argument("robot"),
    click.argument("trajectory"),
    click.option("-o", "--output", required=True, metavar="OUT.csv|OUT.mcap", help="Result file."),
    click.option("--format", "fmt", type=click.Choice(RESULT_FORMATS, case_sensitive=False),
                 help="Output format (default: from the extension)."),
    click.option("--plant", metavar="OTHER_ROBOT.yaml",
                 help="Simulate this robot instead of ROBOT (model mismatch)."),
    click.option("--max-step", type=float, default=MAX_STEP, show_default=True, metavar="H",
                 help="Largest RK4 step, s."),
]


def _track_options(fn):
    for deco in reversed(_TRACK_COMMON):
        fn = deco(fn)
    return fn


@main.command()
@_track_options
@click.option("--poles", type=float, metavar="P",
              help=f"Place all four poles of every joint at -P (1/s); default {POLES:g}.")
@click.option("--gains", "gains_file", metavar="GAINS.yaml",
              help="Explicit gains {K0, K1, K2, K3}, each a number or one per joint.")
@click.option("--initial-error", type=float, default=0.0, show_default=True, metavar="E",
              help="Offset every link position by E (rad or m) at t_0.")
@click.option("--control-period", type=float, metavar="DT",
              help="Sample and hold the control law every DT s (default: continuous).")
@reports_errors
def track(robot, trajectory, output, fmt, plant, max_step, poles, gains_file, initial_error,
          control_period):
    """Closed-loop tracking of TRAJECTORY by feedback linearization (seed Sec. IV).

    Columns: q_d, q, e = q_d - q, tau, theta_m, tau_e (N each)."""
    fmt = output_format(output, fmt)
    if poles is not None and gains_file:
        raise click.UsageError("give --poles or --gains, not both")
    if poles is not None and not 0 < poles <= 1e4:
        raise click.BadParameter(f"must be > 0 and at most 1e4 (1/s), got {poles:g}",
                                 param_hint="--poles")
    if not np.isfinite(initial_error):
        raise click.BadParameter(f"must be finite, got {initial_error}",
                                 param_hint="--initial-error")
    rob, traj, plant_rob = _tracking_inputs(robot, trajectory, plant)
    _check_step(max_step, control_period or traj.sample_time)
    gains = load_gains(gains_file, rob.N) if gains_file else Gains.from_poles(poles or POLES, rob.N)
    if control_period is not None:
        ratio = traj.sample_time / control_period if control_period > 0 else 0.0
        if ratio > 1e6:
            raise click.BadParameter(f"{control_period:g} s is more than 1e6 periods per "
                                     "sample", param_hint="--control-period")
        if not control_period > 0 or abs(ratio - round(ratio)) > 1e-9 * ratio or round(ratio) < 1:
            raise click.BadParameter(f"{control_period:g} s does not divide the sample time "
                                     f"{traj.sample_time:g} s", param_hint="--control-period")
    res = run(rob, traj, gains, initial_error, control_period, plant_rob, max_step)
    extra = {"mode": "closed loop", "gains": json.dumps({k: getattr(gains, k).tolist()
                                                          for k in ("K0", "K1", "K2", "K3")}),
             "initial_error": initial_error, "control_period": control_period or "continuous",
             "integration_step": res.step, "plant": plant or robot}
    _write_tracking(output, fmt, res, rob, traj, (robot, trajectory), extra)
    err = np.abs(res.e).max(axis=0)
    click.echo(f"wrote {output}: {len(res.t)} samples, RK4 step {res.step:g} s; largest |e| "
               f"{err.max():.3g}, final |e| {np.abs(res.e[-1]).max():.3g}")


@main.command()
@_track_options
@reports_errors
def simulate(robot, trajectory, output, fmt, plant, max_step):
    """Apply the feedforward tau_d open loop from the trajectory's exact initial state and
    report how far the link motion drifts from q_d (an end-to-end check)."""
    fmt = output_format(output, fmt)
    rob, traj, plant_rob = _tracking_inputs(robot, trajectory, plant)
    _check_step(max_step, traj.sample_time)
    res = run(rob, traj, None, 0.0, None, plant_rob, max_step)
    extra = {"mode": "open loop", "integration_step": res.step, "plant": plant or robot}
    _write_tracking(output, fmt, res, rob, traj, (robot, trajectory), extra)
    drift = np.abs(res.e).max(axis=0)
    click.echo(f"wrote {output}: {len(res.t)} samples, RK4 step {res.step:g} s; drift "
               f"max |q - q_d| per joint: " + " ".join(f"{d:.3g}" for d in drift))


if __name__ == "__main__":  # pragma: no cover
    main()
