"""Degree-7 splines from samples and through via points, handed on as `Trajectory` knots.

A septic (degree-7) B-spline is one degree-7 polynomial on each span between distinct
knots, and where an interior knot is simple it is C^6.  A degree-7 polynomial on a span
is fixed by q, q', q'', q''' at both ends of the span (`trajectory.py`).  So a septic
spline that is C^3 or smoother *is* a waypoint `Trajectory`: its waypoints are the
spline's breakpoints (its distinct knots), its knots there the spline's value and first
three derivatives.  That is how every spline here reaches the engine, the writers and
`ejnea fit`'s output: nothing downstream knows that a spline was involved.  (Knots of
multiplicity m make the spline C^(6 - m + 1) only; every spline built here has simple
interior knots.)

The numerics are scipy.interpolate's, with k = 7:

- `interpolate`: through every sample, `make_interp_spline`.  Boundary `rest` adds
  q' = q'' = q''' = 0 at both ends (knots at every sample); `free` is scipy's
  not-a-knot spline (no end conditions: the first and last four spans are one
  polynomial each), exact for any degree-7 motion.
- `fit` with a tolerance > 0: the spline with few knots whose largest |fitted - sampled|
  is within the tolerance ("fewest knots", greedily, not provably minimal).  It starts
  from one span, fits the samples by least squares, halves every span where a residual
  exceeds the tolerance, and fits again until none does.  A least-squares fit with
  knots far apart averages the noise out instead of following it, so its derivatives
  are the motion's, not the noise's.  Should the tolerance be below what spans of
  MIN_SPAN_SAMPLES samples can meet (it is below the noise), the fit is the
  interpolating spline.  Boundary `rest` makes q', q'', q''' exactly zero at both
  ends: on a clamped knot vector they depend only on the first (last) four B-spline
  coefficients and vanish when those are equal, so the least-squares problem is solved
  over the coefficient vector with its first four and its last four entries tied
  (a linear reparametrisation c = P c'), with scipy's sparse B-spline design matrix
  and a sparse (banded) solver.
- `via_points`: the C^6 spline through given positions with given end derivatives,
  `make_interp_spline` with knots at the via points.

Cost: O(n k^2) per least-squares pass (the design matrix has k + 1 entries per row, the
normal equations are banded) and at most log2 of the number of samples passes; memory
linear in the number of samples.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import BSpline, make_interp_spline
from scipy.sparse import csc_array, csr_array
from scipy.sparse.linalg import splu

from .registry import BOUNDARIES
from .trajectory import Trajectory

K = 7                    # spline degree: septic
END_ORDERS = (1, 2, 3)   # derivatives that `rest` sets to zero, and a via motion's ends fix
# fewest samples each boundary needs: `rest` is one polynomial through 2 samples with the
# three end conditions at each end; `free` (not-a-knot) needs K + 1 samples
MIN_SAMPLES = dict(zip(BOUNDARIES, (2, K + 1)))
MIN_SPAN_SAMPLES = 8     # a span is halved only while each half keeps this many samples


@dataclass(frozen=True, eq=False)
class Fit:
    """A septic spline as `Trajectory` waypoints, and how well it meets the samples."""
    times: np.ndarray        # (S+1,) breakpoints, from the first to the last sample time
    knots: np.ndarray        # (S+1, 4, N) q, q', q'', q''' at the breakpoints
    residual: np.ndarray     # (N,) largest |fitted - sampled| per joint
    interpolated: bool       # passes through every sample (tolerance 0, or not met otherwise)


def fit(t, y, tolerance=0.0, boundary="free") -> Fit:
    """The septic spline of samples y (n, N) at strictly increasing times t (n,): through
    every sample for tolerance 0, else the few-knot least-squares spline within
    `tolerance` (see the module's docstring).  Inputs are trusted (checked at the
    boundary: io.specs)."""
    t, y = np.asarray(t, float), np.asarray(y, float)
    rest = boundary == "rest"
    spline = None if tolerance == 0 else _within(t, y, tolerance, rest)
    interpolated = spline is None
    if interpolated:
        spline = interpolate(t, y, rest)
    return _as_fit(spline, t, y, rest, interpolated)


def interpolate(t, y, rest) -> BSpline:
    """The septic spline through every sample: q', q'', q''' = 0 at both ends (rest), or
    not-a-knot (free)."""
    if not rest:
        return make_interp_spline(t, y, k=K)
    zero = np.zeros(y.shape[1:])
    ends = [(m, zero) for m in END_ORDERS]
    return make_interp_spline(t, y, k=K, bc_type=(ends, ends))


def via_points(times, positions, start, end) -> Fit:
    """The C^6 septic spline through positions (W, N) at times (W,), with q', q'', q'''
    of `start` (3, N) at the first and of `end` at the last: knots at the via points,
    which it passes exactly (the positions are written into the knots as given)."""
    times, positions = np.asarray(times, float), np.asarray(positions, float)
    bc = tuple([(m, np.asarray(d[m - 1], float)) for m in END_ORDERS] for d in (start, end))
    spline = make_interp_spline(times, positions, k=K, bc_type=bc)
    f = _as_fit(spline, times, positions, False, True)
    f.knots[:, 0] = positions
    f.knots[0, 1:], f.knots[-1, 1:] = start, end
    return f


# ---- least squares within a tolerance ---------------------------------------------------

def _within(t, y, tolerance, rest) -> BSpline | None:
    """Halve the spans where a residual exceeds `tolerance` until none does; None when a
    span that still misses can no longer be halved (the caller then interpolates)."""
    breaks = np.array([t[0], t[-1]])
    while True:
        spline, fitted = _least_squares(t, y, breaks, rest)
        if spline is None:
            return None
        miss = np.abs(fitted - y).max(axis=1) > tolerance               # (n,)
        if not miss.any():
            return spline
        span = np.clip(np.searchsorted(breaks, t, side="right") - 1, 0, len(breaks) - 2)
        count = np.bincount(span, minlength=len(breaks) - 1)
        bad = np.unique(span[miss])
        split = bad[count[bad] >= 2 * MIN_SPAN_SAMPLES]
        if len(split) < len(bad):
            return None
        # halve each by its samples, not its time: both halves keep MIN_SPAN_SAMPLES
        first = np.searchsorted(span, split)                  # span is sorted, like t
        middle = first + count[split] // 2
        breaks = np.sort(np.concatenate([breaks, 0.5 * (t[middle - 1] + t[middle])]))


def _clamped(breaks) -> np.ndarray:
    """The knot vector of a spline with these breakpoints: ends of multiplicity K + 1,
    interior breakpoints simple (C^6)."""
    return np.concatenate([np.full(K, breaks[0]), breaks, np.full(K, breaks[-1])])


def _least_squares(t, y, breaks, rest):
    """min sum |s(t_i) - y_i|^2 over septic splines s with these breakpoints; with `rest`
    over those whose first four and last four coefficients are equal (c = P c').
    Returns s and s(t) (n, N), or (None, None) when the samples do not determine s."""
    knots = _clamped(breaks)
    B = BSpline.design_matrix(t, knots, K)                   # (n, m) sparse, K+1 per row
    m = B.shape[1]
    tie = _tied_ends(m) if rest else np.arange(m)             # column of c' behind each c
    A = csr_array((B.data, tie[B.indices], B.indptr), shape=(B.shape[0], tie[-1] + 1))  # B P
    normal = csc_array(A.T.tocsr() @ A)                       # banded, bandwidth K
    try:
        c = splu(normal, permc_spec="NATURAL").solve(np.asarray(A.T @ y))
    except RuntimeError:          # exactly singular: too few samples under some B-spline
        return None, None
    return BSpline(knots, c[tie], K), A @ c


def _tied_ends(m) -> np.ndarray:
    """c = P c' as an index: c_0..c_3 are c'_0, c_-4..c_-1 are c'_-1 (m - 6 unknowns)."""
    return np.clip(np.arange(m) - 3, 0, m - 7)


# ---- spline -> trajectory knots ---------------------------------------------------------

def _as_fit(spline, t, y, rest, interpolated) -> Fit:
    """Breakpoints and their q, q', q'', q''' (module docstring); with `rest` the end
    derivatives set to the exact zeros they are up to rounding."""
    breaks = np.unique(spline.t[K:-K])
    knots = np.stack([spline(breaks, nu) for nu in range(4)], axis=1)    # (S+1, 4, N)
    if rest:
        knots[0, 1:] = knots[-1, 1:] = 0.0
    residual = np.abs(spline(t) - y).max(axis=0)
    return Fit(times=breaks, knots=knots, residual=residual, interpolated=interpolated)


def cut(f: Fit, end) -> Fit:
    """The fit up to `end` (inside its span): the breakpoints before it, then `end` with
    the spline's value and first three derivatives there.  A degree-7 piece is fixed by
    those at its two ends, so the piece ending at `end` is the very polynomial it was."""
    whole = Trajectory(name="", unit="rad", sample_time=1.0, times=f.times, knots=f.knots)
    at = whole.evaluate(np.array([end]), left=True)[:4, 0]          # (4, N)
    keep = f.times < end
    return Fit(times=np.append(f.times[keep], end),
               knots=np.concatenate([f.knots[keep], at[None]]),
               residual=f.residual, interpolated=f.interpolated)
