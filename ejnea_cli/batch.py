"""Many feedforward jobs: every robot x trajectory pair of a manifest, in parallel.

Jobs run in a pool of long-lived worker processes (or on a Dask cluster through its
concurrent.futures executor); each worker parses a spec file once and keeps it.
A failing job becomes a failed row of the summary, never a crash of the batch.
"""
from __future__ import annotations

import csv
import glob
import io
import os
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import asdict, dataclass, field
from pathlib import Path

from .specs import Node, SpecError, read_yaml

MANIFEST_FIELDS = ("output_dir", "format", "jobs")
JOB_FIELDS = ("robot", "trajectory")
SUMMARY_COLUMNS = ("job", "robot", "trajectory", "status", "error", "samples",
                   "max_phi_deg", "peak_tau", "max_diff_pct", "output")


@dataclass(frozen=True)
class Job:
    name: str           # <robot stem>__<trajectory stem>
    robot: str
    trajectory: str
    output: str
    fmt: str
    plot_dir: str | None = None


@dataclass
class JobResult:
    job: str
    robot: str
    trajectory: str
    status: str                     # ok | failed | skipped
    error: str = ""
    samples: int | str = ""
    max_phi_deg: float | str = ""
    peak_tau: float | str = ""
    max_diff_pct: float | str = ""
    output: str = ""


@dataclass
class Batch:
    output_dir: Path
    fmt: str
    jobs: list = field(default_factory=list)


def _expand(pattern: str, base: Path, node: Node, key: str):
    full = pattern if os.path.isabs(pattern) else str(base / pattern)
    matches = sorted(glob.glob(full)) if glob.has_magic(full) else [full]
    if not matches:
        raise node.error(key, f"'{pattern}' matches no file")
    return matches


def load_manifest(path) -> Batch:
    """The manifest's jobs: `robot` and `trajectory` may be globs relative to the
    manifest; each entry expands to all pairs."""
    data, source, base = read_yaml(path, "manifest")
    top = Node(data, source)
    top.check_keys(MANIFEST_FIELDS, required=("output_dir", "jobs"))
    fmt = data.get("format", "csv")
    if fmt not in ("csv", "mcap"):
        raise top.error("format", f"unknown format {fmt!r} (valid: csv, mcap)")
    out_dir = Path(top.string("output_dir"))
    out_dir = out_dir if out_dir.is_absolute() else base / out_dir
    pairs = []
    for entry in top.list("jobs"):
        entry.check_keys(JOB_FIELDS, required=JOB_FIELDS)
        robots = _expand(entry.string("robot"), base, entry, "robot")
        trajs = _expand(entry.string("trajectory"), base, entry, "trajectory")
        pairs += [(r, t) for r in robots for t in trajs]
    return plan(pairs, out_dir, fmt)


def plan(pairs, output_dir, fmt, plot=False) -> Batch:
    """Jobs for (robot, trajectory) pairs, named <robot stem>__<trajectory stem>."""
    output_dir = Path(output_dir)
    jobs, seen = [], set()
    for r, t in pairs:
        name = f"{Path(r).stem}__{Path(t).stem}"
        if name in seen:
            continue
        seen.add(name)
        jobs.append(Job(name, str(r), str(t), str(output_dir / f"{name}.{fmt}"), fmt,
                        str(output_dir / name) if plot else None))
    return Batch(output_dir, fmt, jobs)


# ---- one job, in a worker ---------------------------------------------------------------

_SPECS = {}


def _cached(loader, path):
    """Parse each spec file once per worker (re-read if the file changed)."""
    st = os.stat(path)
    key = (loader.__name__, os.path.abspath(path), st.st_mtime_ns, st.st_size)
    if key not in _SPECS:
        _SPECS[key] = loader(path)
    return _SPECS[key]


def feedforward_to_file(robot, traj, output, fmt, attachments=(), plot_dir=None):
    """Compute the feedforward of `robot` along `traj`, write it atomically to `output`
    and, if asked, draw the figures; returns the run's Summary."""
    from .nominal import Summary, feedforward_chunks
    from .outputs import write_result
    from .specs import check_pair

    check_pair(robot, traj)
    summary = Summary(robot)
    chunks = summary.watch(feedforward_chunks(robot, traj))
    keep = []
    if plot_dir is not None:
        chunks = _keeping(chunks, keep)
    write_result(output, fmt, chunks, robot, traj, attachments)
    if plot_dir is not None:
        from .nominal import FeedforwardResult
        from .plot import plot_result
        plot_result(FeedforwardResult.concatenate(keep), robot, traj, plot_dir)
    return summary


def _keeping(chunks, keep):
    for part in chunks:
        keep.append(part)
        yield part


def run_job(job: Job) -> JobResult:
    """Run one job; every error becomes a failed result (never raises)."""
    from .outputs import OutputError
    from .specs import load_robot, load_trajectory

    res = JobResult(job.name, job.robot, job.trajectory, "failed", output=job.output)
    try:
        robot = _cached(load_robot, job.robot)
        traj = _cached(load_trajectory, job.trajectory)
        s = feedforward_to_file(robot, traj, job.output, job.fmt, (job.robot, job.trajectory),
                                job.plot_dir)
    except FileNotFoundError as e:
        res.error = f"{e.filename}: no such file"
    except (SpecError, OutputError, OSError, ValueError) as e:
        res.error = str(e)
    except Exception as e:  # a bug must not take the batch down; report it in the row
        res.error = f"internal error: {type(e).__name__}: {e}"
    else:
        res.status, res.samples = "ok", s.samples
        res.max_phi_deg = round(s.max_phi_deg, 6)
        res.peak_tau = round(float(s.peak_tau.max()), 6)
        res.max_diff_pct = round(s.diff_percent, 6)
    return res


def _warm_up():
    """Worker initializer: load the compiled engine once per worker."""
    from . import engine  # noqa: F401


# ---- the batch ---------------------------------------------------------------------------

def run_batch(batch: Batch, workers=None, scheduler=None, skip_existing=False, progress=None):
    """Run every job; returns the JobResults in job order.  `progress(result, done, total)`
    is called as each job finishes."""
    results = {}
    todo = []
    for job in batch.jobs:
        if skip_existing and os.path.exists(job.output):
            results[job.name] = JobResult(job.name, job.robot, job.trajectory, "skipped",
                                          output=job.output)
        else:
            todo.append(job)
    total, done = len(batch.jobs), len(results)
    for r in results.values():
        if progress:
            progress(r, done, total)
    if todo:
        executor, client = _executor(workers, scheduler, len(todo))
        try:
            pending = {executor.submit(run_job, job) for job in todo}
            while pending:
                finished, pending = wait(pending, return_when=FIRST_COMPLETED)
                for fut in finished:
                    r = fut.result()
                    results[r.job] = r
                    done += 1
                    if progress:
                        progress(r, done, total)
        except BaseException:
            for fut in pending:
                fut.cancel()
            executor.shutdown(wait=True, cancel_futures=True)
            raise
        finally:
            executor.shutdown(wait=True)
            if client is not None:
                client.close()
    return [results[j.name] for j in batch.jobs]


def _executor(workers, scheduler, njobs):
    if scheduler:
        try:
            from distributed import Client
        except ImportError:
            raise SpecError("--scheduler", None, "needs the 'dask' extra: pip install 'ejnea-cli[dask]'") from None
        try:
            client = Client(scheduler, timeout="10s")
        except Exception as e:
            raise SpecError("--scheduler", None, f"cannot connect to {scheduler}: {e}") from None
        return client.get_executor(pure=False), client
    n = max(1, min(workers or os.cpu_count() or 1, njobs))
    return ProcessPoolExecutor(max_workers=n, initializer=_warm_up), None


def write_summary(path, results):
    """summary.csv: one row per job (written atomically)."""
    from .outputs import atomic_file

    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=SUMMARY_COLUMNS, lineterminator="\n")
    w.writeheader()
    for r in results:
        w.writerow(asdict(r))
    with atomic_file(path) as f:
        f.write(buf.getvalue().encode())


def summary_table(results) -> str:
    """A plain-text table of the results, for the terminal."""
    rows = [("job", "status", "samples", "max|phi| deg", "peak|tau|", "max diff %")]
    for r in results:
        fmt = lambda x, spec: format(x, spec) if isinstance(x, (int, float)) else str(x)
        rows.append((r.job, r.status, str(r.samples), fmt(r.max_phi_deg, ".3f"),
                     fmt(r.peak_tau, ".4g"), fmt(r.max_diff_pct, ".3f")))
    widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(row, widths)).rstrip() for row in rows]
    return "\n".join(lines)
