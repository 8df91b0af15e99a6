"""Long series decimated for drawing, while they stream past, without losing a peak.

    env = Envelope(("q", "tau"), max_points=20_000, span=(t0, t1))
    for t, values in chunks:            # t (n,) increasing, values {name: (n, N)}
        env.add(t, values)
    t, series = env.result()            # at most max_points rows

Up to `max_points` samples are kept as they are.  Beyond that the time span [t0, t1] is
cut into B = max_points // 4 equal buckets (5000 for the default 20,000: several per
pixel column of a figure), and each bucket keeps four rows per joint: its first sample,
its smallest and its largest value in the order they occurred, and its last sample.  The
four rows are drawn at evenly spaced times across the bucket (its first sample's time to
its last's), so every value a bucket held lies between the lines drawn in it, the peaks
included, and consecutive buckets join at their real first and last samples.  The memory
is that of the B buckets, whatever the length of the series.
"""
from __future__ import annotations

import os

import numpy as np

ROWS_PER_BUCKET = 4      # first, the earlier extreme, the later extreme, last
ABS = "|{}|"             # the name of the series |x| of x, decimated on its own (log axes)


class Envelope:
    """Min/max envelope per bucket of time of several (T, N) series (see the module)."""

    def __init__(self, names, max_points: int, span=None, columns=None):
        """`span`: (t0, t1), or a function giving it, asked only when the samples
        outgrow max_points (0: never decimate); `columns`: N, needed only to start the
        buckets before any sample (`start_buckets`)."""
        self.columns = columns
        self.names = tuple(names)
        self.max_points = int(max_points)
        self.buckets = max(2, self.max_points // ROWS_PER_BUCKET)
        self._span = span
        self._raw_t, self._raw = [], {q: [] for q in self.names}
        self._kept = 0
        self.state = None                  # the buckets, once decimating

    @property
    def decimating(self) -> bool:
        return self.state is not None

    def add(self, t, values):
        t = np.asarray(t, float)
        if self.state is None:
            self._raw_t.append(t)
            for q in self.names:
                self._raw[q].append(np.asarray(values[q], float))
            self._kept += len(t)
            if self.max_points > 0 and self._kept > self.max_points:
                self._start_buckets()
            return
        self._fold(t, {q: np.asarray(values[q], float) for q in self.names})

    def start_buckets(self):
        """Decimate from now on, whatever the number of samples (the samples so far
        folded in)."""
        if self.state is None:
            self._start_buckets()

    def absorb(self, state, seen):
        """Take in the buckets of another Envelope of the same names, max_points and
        span that received the `seen` samples following this one's (see `parallel`)."""
        self.start_buckets()
        a, b = self.state, state
        had, has = a["count"] > 0, b["count"] > 0
        a["t_first"] = np.where(had, a["t_first"], b["t_first"])
        a["t_last"] = np.where(has, b["t_last"], a["t_last"])
        for q in self.names:
            a["first"][q] = np.where(had[:, None], a["first"][q], b["first"][q])
            a["last"][q] = np.where(has[:, None], b["last"][q], a["last"][q])
            for key, at, better in (("lo", "lo_at", np.less), ("hi", "hi_at", np.greater)):
                take = better(b[key][q], a[key][q])        # ties keep the earlier sample
                a[key][q] = np.where(take, b[key][q], a[key][q])
                a[at][q] = np.where(take, b[at][q] + self._seen, a[at][q])
        a["count"] = a["count"] + b["count"]
        self._seen += seen

    def _start_buckets(self):
        span = self._span() if callable(self._span) else self._span
        t0, t1 = (float(x) for x in span)
        raw_t = np.concatenate(self._raw_t) if self._raw_t else np.zeros(0)
        raw = {q: np.concatenate(v) for q, v in self._raw.items()} if self._raw_t else {}
        self._raw_t, self._raw = [], {}
        B = self.buckets
        self.t0, self.scale = t0, (B / (t1 - t0) if t1 > t0 else 0.0)
        n = {q: raw[q].shape[1] if raw else self.columns for q in self.names}
        self.state = {
            "count": np.zeros(B, np.int64),
            "t_first": np.zeros(B), "t_last": np.zeros(B),
            "first": {q: np.zeros((B, n[q])) for q in self.names},
            "last": {q: np.zeros((B, n[q])) for q in self.names},
            "lo": {q: np.full((B, n[q]), np.inf) for q in self.names},
            "hi": {q: np.full((B, n[q]), -np.inf) for q in self.names},
            "lo_at": {q: np.zeros((B, n[q]), np.int64) for q in self.names},
            "hi_at": {q: np.zeros((B, n[q]), np.int64) for q in self.names},
        }
        self._seen = 0
        self._fold(raw_t, raw)

    def bucket_of(self, t):
        """The bucket of each time (the last bucket takes t1 and anything after it)."""
        b = np.floor((np.asarray(t, float) - self.t0) * self.scale)
        return np.clip(b, 0, self.buckets - 1).astype(np.int64)

    def _fold(self, t, values):
        n = len(t)
        if n == 0:
            return
        s = self.state
        b = self.bucket_of(t)
        starts = np.flatnonzero(np.r_[True, b[1:] != b[:-1]])
        ends = np.r_[starts[1:], n] - 1
        ub = b[starts]
        fresh = s["count"][ub] == 0
        s["t_first"][ub] = np.where(fresh, t[starts], s["t_first"][ub])
        s["t_last"][ub] = t[ends]
        s["count"][ub] += ends - starts + 1
        index = self._seen + np.arange(n)
        for q in self.names:
            v = values[q]
            s["first"][q][ub] = np.where(fresh[:, None], v[starts], s["first"][q][ub])
            s["last"][q][ub] = v[ends]
            for key, at, reduce, better in (("lo", "lo_at", np.minimum, np.less),
                                            ("hi", "hi_at", np.maximum, np.greater)):
                ext = reduce.reduceat(v, starts, axis=0)
                # the first sample of each run that holds its extreme
                hit = np.where(v == np.repeat(ext, ends - starts + 1, axis=0),
                               index[:, None], np.iinfo(np.int64).max)
                where = np.minimum.reduceat(hit, starts, axis=0)
                old = s[key][q][ub]
                take = better(ext, old)              # ties keep the earlier sample
                s[key][q][ub] = np.where(take, ext, old)
                s[at][q][ub] = np.where(take, where, s[at][q][ub])
        self._seen += n

    def result(self):
        """(t, {name: (T', N)}): every sample as it came when there were at most
        max_points, else four rows per bucket that received samples (see the module)."""
        if self.state is None:
            if not self._raw_t:
                return np.zeros(0), {q: np.zeros((0, 0)) for q in self.names}
            return (np.concatenate(self._raw_t),
                    {q: np.concatenate(v) for q, v in self._raw.items()})
        s = self.state
        used = np.flatnonzero(s["count"] > 0)
        t0, t1 = s["t_first"][used], s["t_last"][used]
        k = ROWS_PER_BUCKET
        t = (t0[:, None] + (t1 - t0)[:, None] * (np.arange(k) / (k - 1))).reshape(-1)
        series = {}
        for q in self.names:
            lo, hi = s["lo"][q][used], s["hi"][q][used]
            lo_first = s["lo_at"][q][used] <= s["hi_at"][q][used]
            rows = np.stack([s["first"][q][used], np.where(lo_first, lo, hi),
                             np.where(lo_first, hi, lo), s["last"][q][used]], axis=1)
            series[q] = rows.reshape(len(used) * k, -1)
        return t, series


# ---- a long file's envelope on several cores ---------------------------------------------

def parallel(path, names, max_points, span, columns, parts, progress=None):
    """The Envelope (decimating) of the result file at `path` (see `reading`), its chunks
    cut into `parts` consecutive runs, each read by a process of its own (this one takes
    the first), the buckets merged in order; the series named ABS.format(x) are |x|.
    None when a part finds a value or a time that is not as ejnea writes it (non-finite,
    or times not increasing): the caller reads the file again, in one piece, to say what
    and where."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor
    args = (str(path), tuple(names), max_points, tuple(span), columns, parts)
    ctx = multiprocessing.get_context("spawn")
    pool = ProcessPoolExecutor(parts - 1, mp_context=ctx, initializer=_quiet_child,
                               initargs=(os.getpid(),))
    try:
        futures = [pool.submit(envelope_of_part, *args, k) for k in range(1, parts)]
        results = [envelope_of_part(*args, 0, progress)] + [f.result() for f in futures]
    finally:
        for proc in list((getattr(pool, "_processes", None) or {}).values()):
            proc.kill()                        # nothing of value is left in them
        pool.shutdown(wait=True, cancel_futures=True)
    if any(r is None for r in results):
        return None
    env = Envelope(names, max_points, span, columns)
    last = -np.inf
    for state, seen, first_t, last_t in results:
        if seen:
            if not first_t > last:
                return None                    # the parts do not follow one another
            env.absorb(state, seen)
            last = last_t
    return env


def envelope_of_part(path, names, max_points, span, columns, parts, k, progress=None):
    """(the buckets, samples, first t, last t) of part k of `parallel`, or None.
    `progress(fraction)`: as the chunks pass (part 0 stands for all: the parts are read
    alike, at once)."""
    from ..core.errors import OutputError
    from .reading import open_result
    env = Envelope(names, max_points, span, columns)
    env.start_buckets()
    plain = [q for q in names if q not in {ABS.format(x) for x in names}]
    absolute = {ABS.format(x): x for x in plain if ABS.format(x) in names}
    try:
        f = open_result(path).part(k, parts)
        first, last, seen = None, -np.inf, 0
        for t, values in f.chunks(plain):
            if not (np.isfinite(t).all() and t[0] > last and (np.diff(t) > 0).all()
                    and all(np.isfinite(v).all() for v in values.values())):
                return None
            values = dict(values)
            for name, x in absolute.items():
                values[name] = np.abs(values[x])
            env.add(t, values)
            first = t[0] if first is None else first
            last, seen = t[-1], seen + len(t)
            if progress is not None:
                progress(min(1.0, (last - span[0]) * parts / (span[1] - span[0])))
    except OutputError:
        return None
    return env.state, seen, first, last


def _quiet_child(parent):
    """A reading process: a stop signal is its parent's to handle (the parent kills it),
    and it ends with its parent (Linux's PR_SET_PDEATHSIG)."""
    import signal
    for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(s, signal.SIG_IGN)
    try:
        import ctypes
        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL, 0, 0, 0)
    except (OSError, AttributeError):
        pass
    if os.getppid() != parent:
        os._exit(1)
