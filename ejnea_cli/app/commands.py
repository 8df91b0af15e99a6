"""What each `ejnea` command does, once `cli` has parsed its arguments (the functions
have the commands' names and parameters)."""
from __future__ import annotations

import json
import os
import sys

import click
import numpy as np

from ..core.control import Gains, integration_plan, run
from ..core.cores import CORES
from ..core import limits as limits_mod
from ..core.errors import OutputError, SpecError
from ..core.model import Robot
from ..core.nominal import check_at_rest, check_pair, feedforward_chunks
from ..core.registry import POLES, POLES_RANGE, TRACK, VERSION
from ..io.results import atomic_file, output_format, output_target, refuse_inputs
from ..io.specs import (dump_spec, load_any, load_gains, load_robot, load_trajectory,
                        read_yaml, retimed_spec, sampled_trajectory, trajectory_from_mapping,
                        waypoints_text)
from . import stops
from .batch import (Interrupted, job_format, load_manifest, plan, run_batch, summary_table,
                    write_summary)
from .pipeline import feedforward_to_file, write_result
from .report import fail as _fail


LIMITS_EXCEEDED = 3      # the exit status of --check-limits when a limit is exceeded


def feedforward(robot, trajectory, output, fmt, profile, plot_to, check_limits=False):
    target = output_target(output, fmt, profile)
    rob = load_robot(robot)
    traj = load_trajectory(trajectory, rob.joint_names)
    summary = feedforward_to_file(rob, traj, output, target.fmt, (robot, trajectory), plot_to,
                                  profile=target.profile)
    click.echo(f"wrote {output}: {summary.line()}")
    if plot_to:
        click.echo(_wrote_figures(summary.figures, plot_to))
    if check_limits and summary.limits.status == "exceeded":
        sys.exit(LIMITS_EXCEEDED)


def retime(robot, trajectory, output, margin):
    """The shortest uniform time scaling that keeps every limit (core.limits.retime),
    written as the trajectory's own spec form."""
    if not 0.0 <= margin < 1.0:
        raise click.BadParameter(f"must be in [0, 1), got {margin:g}", param_hint="--margin")
    rob = load_robot(robot)
    data, source, _ = read_yaml(trajectory, "trajectory")
    traj = trajectory_from_mapping(data, source)
    refuse_inputs(output, [robot, trajectory, rob.source.get("urdf")])
    retimed_spec(data, traj, source)        # a form it cannot write fails before the search
    res = limits_mod.retime(rob, traj, margin)
    spec = retimed_spec(data, res.trajectory, source)
    span = traj.times[-1] - traj.times[0]
    held = f" with margin {margin:g}" if margin else ""
    header = (f"{os.path.basename(trajectory)} retimed by ejnea {VERSION} for robot "
              f"'{rob.name}'{held}: every time x {res.s:.6g}")
    with atomic_file(output) as f:
        f.write(dump_spec(spec, header).encode("utf-8"))
    click.echo(f"wrote {output}: s = {res.s:.4g}, duration {span * res.s:.6g} s (was "
               f"{span:g} s); binding: {res.binding.binding_text()}")


def plot(result, output, fmt, which, robot):
    from ..io import plot as plotting

    plotting.target(output, fmt, len(set(which)) or len(plotting.ALL))   # check before reading
    rob = load_robot(robot) if robot else None
    t, series, meta = plotting.load(result, rob, processes=True)
    which = plotting.select(meta["kind"], which, result)   # K in range for the file's kind
    plotting.target(output, fmt, len(which))
    written = plotting.save(plotting.figures(t, series, meta, which), output, fmt)
    click.echo(_wrote_figures(written, output))


def _wrote_figures(paths, output) -> str:
    if len(paths) == 1:
        return f"wrote {paths[0]}"
    return f"wrote {len(paths)} figures to {output}: " + ", ".join(p.name for p in paths)


def validate(files, check_limits=False):
    """Each file's one-line summary; given ROBOT TRAJ, also the pair's (joint count, and
    the limits along the motion when the robot defines any)."""
    failed, loaded = 0, []
    for path in files:
        try:
            spec = load_any(path)
            loaded.append(spec)
            click.echo(describe(spec, path))
        except SpecError as e:
            click.echo(f"error: {e}", err=True)
            failed += 1
        except BrokenPipeError:     # the reader of stdout went away: stop (see `cli`)
            raise
        except Exception as e:  # a bug: one line for this file, then the others
            click.echo(f"error: {path}: internal error: {type(e).__name__}: {e}", err=True)
            failed += 1
    exceeded = False
    if not failed and len(files) == 2 and isinstance(loaded[0], Robot) and \
            not isinstance(loaded[1], Robot):
        try:
            line, exceeded = describe_pair(*loaded)
            click.echo(f"{files[0]} + {files[1]}: ok: {line}")
        except SpecError as e:
            click.echo(f"error: {e}", err=True)
            failed += 1
    if failed:
        sys.exit(1)
    if check_limits and exceeded:
        sys.exit(LIMITS_EXCEEDED)


def describe_pair(robot, traj):
    """(the pair's summary, whether a limit is exceeded): the joint counts agree, and the
    limits along the motion (its feedforward computed, nothing written)."""
    check_pair(robot, traj)
    check = limits_mod.LimitCheck(robot)
    if robot.limits.defined:
        for part in feedforward_chunks(robot, traj):
            check.update(part)
    return f"{robot.N} joints each; {check.text()}", check.status == "exceeded"


def fit(samples, output, tolerance, boundary, unit, joints, topic, sample_time):
    ref = CommandLine(samples)
    names = [j.strip() for j in joints.split(",")] if joints is not None else None
    if names is not None and not all(names):
        raise ref.error("joints", f"expected names separated by commas, got {joints!r}")
    refuse_inputs(output, [samples])
    traj = sampled_trajectory(ref, samples, os.path.splitext(os.path.basename(samples))[0],
                              unit, tolerance, boundary, names, topic, sample_time)
    with atomic_file(output) as f:
        f.write(waypoints_text(traj, fit_comment(traj)))
    click.echo(f"wrote {output}: {fit_line(traj)}")


class CommandLine:
    """Errors about `ejnea fit`'s choices: the samples file, and the option."""

    def __init__(self, samples):
        self.samples = samples

    def error(self, field, message):
        root = field.split("[")[0].split(".")[0]
        return SpecError(self.samples, None if root == "samples" else
                         "--" + root.replace("_", "-"), message)


def fit_line(traj) -> str:
    """How a fitted trajectory meets its samples, for `fit` and `validate`."""
    info = traj.source["fit"]
    how = "interpolated" if info["interpolated"] else f"tolerance {info['tolerance']:g}"
    worst = " ".join(f"{n} {r:.3g}" for n, r in zip(info["joints"], info["residual"]))
    return (f"{info['knots']} knots ({how}, boundary {info['boundary']}), t = "
            f"{traj.times[0]:g}..{traj.times[-1]:g} s every {traj.sample_time:g} s; largest "
            f"|fitted - sampled| per joint ({traj.unit}, m if prismatic): {worst}")


def fit_comment(traj) -> str:
    return (f"Written by `ejnea fit` (ejnea {VERSION}) from "
            f"{os.path.basename(traj.source['samples'])}:\n{fit_line(traj)}")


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
            f"every {spec.sample_time:g} s, unit {spec.unit}"
            + (f"; fitted to {os.path.basename(spec.source['samples'])}: "
               f"{fit_line(spec).partition('; ')[2]}" if "fit" in spec.source else ""))


def batch(manifest, robot, trajectories, output_dir, fmt, profile, workers, scheduler,
          connect_timeout, skip_existing, plot):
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
        if workers and not scheduler and workers > CORES:
            click.echo(f"warning: -j {workers} is more than the {CORES} cores here: the "
                       f"workers share them (at most {len(job_set.jobs)}, one per job, start)",
                       err=True)
        results = run_batch(job_set, workers, scheduler, skip_existing, progress,
                            connect_timeout)
    except Interrupted as e:
        stopped = e
    finally:
        if bar is not None:
            bar.__exit__(None, None, None)
    if stopped is not None:
        _fail(f"{stopped}; their outputs are complete and nothing half-written is left "
              "(rerun with --skip-existing to resume)", stops.status(stopped.signum))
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
    rob = load_robot(robot)
    traj = load_trajectory(trajectory, rob.joint_names)
    check_pair(rob, traj)
    plant_rob = rob
    if plant:
        plant_rob = load_robot(plant)
        if plant_rob.N != rob.N:
            raise click.UsageError(f"--plant {plant}: has {plant_rob.N} joints but {robot} has {rob.N}")
    start = traj.evaluate(traj.times[:1], traj.si_scale(rob))[0, 0]
    for r in {id(rob): rob, id(plant_rob): plant_rob}.values():
        check_at_rest(r, start, "the start of the motion")
    return rob, traj, plant_rob


def _check_step(max_step, traj, control_period=None):
    """A positive RK4 step, at most a million of them per sample (or control) period and
    MAX_STEPS in all."""
    if not max_step > 0:
        raise click.BadParameter(f"must be > 0, got {max_step:g}", param_hint="--max-step")
    period = control_period or traj.sample_time
    if period / max_step > 1e6:
        raise click.BadParameter(f"{max_step:g} s gives more than 1e6 RK4 steps per "
                                 f"{period:g} s period", param_hint="--max-step")
    try:
        integration_plan(traj, control_period, max_step)
    except ValueError as e:
        raise click.BadParameter(str(e).removeprefix("max_step: "),
                                 param_hint="--max-step") from None


def _write_tracking(output, fmt, res, rob, traj, inputs, extra):
    write_result(output, fmt, [res], rob, traj, inputs, TRACK, extra)


def track(robot, trajectory, output, fmt, plant, max_step, poles, gains_file, initial_error,
          control_period):
    fmt = output_format(output, fmt)
    if poles is not None and gains_file:
        raise click.UsageError("give --poles or --gains, not both")
    if poles is not None and not POLES_RANGE[0] <= poles <= POLES_RANGE[1]:
        raise click.BadParameter(f"must be in [{POLES_RANGE[0]:g}, {POLES_RANGE[1]:g}] (1/s), "
                                 f"got {poles:g}", param_hint="--poles")
    if not np.isfinite(initial_error):
        raise click.BadParameter(f"must be finite, got {initial_error}",
                                 param_hint="--initial-error")
    rob, traj, plant_rob = _tracking_inputs(robot, trajectory, plant)
    gains = load_gains(gains_file, rob.N) if gains_file else Gains.from_poles(poles or POLES, rob.N)
    if control_period is not None:
        ratio = traj.sample_time / control_period if control_period > 0 else 0.0
        if ratio > 1e6:
            raise click.BadParameter(f"{control_period:g} s is more than 1e6 periods per "
                                     "sample", param_hint="--control-period")
        if not control_period > 0 or abs(ratio - round(ratio)) > 1e-9 * ratio or round(ratio) < 1:
            raise click.BadParameter(f"{control_period:g} s does not divide the sample time "
                                     f"{traj.sample_time:g} s", param_hint="--control-period")
    _check_step(max_step, traj, control_period)
    res = run(rob, traj, gains, initial_error, control_period, plant_rob, max_step)
    extra = {"mode": "closed loop", "gains": json.dumps({k: getattr(gains, k).tolist()
                                                          for k in ("K0", "K1", "K2", "K3")}),
             "initial_error": initial_error, "control_period": control_period or "continuous",
             "integration_step": res.step, "plant": plant or robot}
    _write_tracking(output, fmt, res, rob, traj, (robot, trajectory), extra)
    err = np.abs(res.e).max(axis=0)
    click.echo(f"wrote {output}: {len(res.t)} samples, RK4 step {res.step:g} s; largest |e| "
               f"{err.max():.3g}, final |e| {np.abs(res.e[-1]).max():.3g}")


def simulate(robot, trajectory, output, fmt, plant, max_step):
    fmt = output_format(output, fmt)
    rob, traj, plant_rob = _tracking_inputs(robot, trajectory, plant)
    _check_step(max_step, traj)
    res = run(rob, traj, None, 0.0, None, plant_rob, max_step)
    extra = {"mode": "open loop", "integration_step": res.step, "plant": plant or robot}
    _write_tracking(output, fmt, res, rob, traj, (robot, trajectory), extra)
    drift = np.abs(res.e).max(axis=0)
    click.echo(f"wrote {output}: {len(res.t)} samples, RK4 step {res.step:g} s; drift "
               f"max |q - q_d| per joint: " + " ".join(f"{d:.3g}" for d in drift))
