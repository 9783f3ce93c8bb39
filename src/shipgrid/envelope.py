"""Continuous-time voltage figures: extremes, band times and mean deviation of Vo(t).

The figures hold between the samples and come from the plant integration that already
runs.

The plant integrator returns the state on a fine grid inside every integration segment
(:func:`envelope_step`: a fraction of the period of the fastest mode of the plant), and
the bus-voltage derivative dVo/dt = f(x, u, d)₀ is evaluated at the same points. On each
grid interval [t_i, t_i+1] of length h the voltage is the cubic Hermite interpolant of
(Vo_i, Vo'_i, Vo_i+1, Vo'_i+1)::

    p(s) = c0 + c1 s + c2 s² + c3 s³,  s = (t − t_i)/h ∈ [0, 1]
    c0 = Vo_i,  c1 = h Vo'_i,  c2 = 3ΔV − 2h Vo'_i − h Vo'_i+1,  c3 = −2ΔV + h Vo'_i + h Vo'_i+1

whose interpolation error is at most h⁴/384 · max|Vo⁗| on the interval. The extremes of p
(roots of p′), the measure of {|p − V_ref| > b·V_ref} for the bands b (roots of p − level
on the monotone pieces of p, by Newton's method inside each root's bracket) and
∫|p − V_ref| dt are exact for the interpolant. The error bound is estimated a posteriori
from the jumps of p‴ between neighbouring intervals (Vo⁗ ≈ Δp‴/h) and reported with the
figures.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields, replace

import numpy as np
from numpy.typing import NDArray

from .arrays import FloatArray
from .errors import ConfigError
from .excursions import Excursions, from_pieces, join_all

BANDS: tuple[float, float] = (0.01, 0.04)
"""The voltage bands whose continuous exceedance time is measured: ±1 % and ±4 % of V_ref
(the ±4 % band is the OCP's soft voltage constraint)."""

POINTS_PER_PERIOD = 8
"""Envelope grid points per period 2π/|λ|max of the fastest eigenvalue of the plant: the
Hermite error bound (h·|λ|)⁴/384 of a mode is then ≈ 6·10⁻⁶ of its amplitude."""

MAX_STEP = 1e-3
"""Largest envelope grid step (s), whatever the plant's modes."""

_BISECTIONS = 52
"""At most this many steps for a band crossing: as many as bisection alone would take to
2⁻⁵² of a grid interval, the bound should every Newton step leave the crossing's bracket
(each such step bisects instead)."""

_ROOT_TOL = 1e-12
"""A crossing is found when its last step moved it by at most this (in grid intervals, a
fraction of a femtosecond on any envelope grid): the rounding of p near a crossing of a
kilovolt level moves Newton's steps by more than 2⁻⁵², so that bound would never be met."""


MAX_POINTS_PER_SAMPLE = 100_000
"""The most envelope grid points one sample may take (a mode of ≈ 250 kHz at t_s = 50 ms):
a plant whose fastest mode needs more is refused rather than integrated on a grid that
would not fit in memory."""


def envelope_step(eigenvalues: NDArray[np.inexact], t_s: float) -> float:
    """Grid step h of the envelope: 2π / (:data:`POINTS_PER_PERIOD` · max|λ|).

    At most :data:`MAX_STEP` and ``t_s``.

    Raises
    ------
    ConfigError
        If a sample would take more than :data:`MAX_POINTS_PER_SAMPLE` points: the grid's
        capacitances and inductances make a mode far faster than any power system's.
    """
    lam = float(np.max(np.abs(eigenvalues))) if len(eigenvalues) else 0.0
    h = 2.0 * math.pi / (POINTS_PER_PERIOD * lam) if lam > 0 else MAX_STEP
    h = min(h, MAX_STEP, t_s)
    if not t_s <= MAX_POINTS_PER_SAMPLE * h:
        raise ConfigError(
            f"grid: the plant's fastest mode (|λ| = {lam:.3g} rad/s) would take "
            f"{t_s / h:.3g} envelope points per sample of t_s = {t_s:g} s, more than "
            f"{MAX_POINTS_PER_SAMPLE}: check the capacitances (C_eq, the buses' C) and "
            f"inductances (the units' and lines' L), which set it")
    return h


@dataclass(frozen=True, kw_only=True)
class IntervalEnvelope:
    """Continuous-time figures of Vo(t) on every sampling interval [t_k, t_k+1].

    Attributes
    ----------
    v_min, v_max
        Smallest and largest Vo on the interval (V), shape ``(N,)``.
    t_min, t_max
        When they occur (s).
    outside
        Time with |Vo − V_ref| > b·V_ref (s) for each b of :data:`BANDS`, shape
        ``(N, len(BANDS))``.
    abs_dev
        ∫ |Vo − V_ref| dt over the interval (V·s).
    error_V
        A posteriori estimate of the interpolation error of Vo on the interval (V).
    step
        Envelope grid step (s).
    """

    v_min: FloatArray
    v_max: FloatArray
    t_min: FloatArray
    t_max: FloatArray
    outside: FloatArray
    abs_dev: FloatArray
    error_V: FloatArray
    step: float

    @property
    def n(self) -> int:
        """Number of intervals."""
        return len(self.v_min)

    @classmethod
    def empty(cls, step: float = 0.0) -> IntervalEnvelope:
        """No interval."""
        z = np.zeros(0)
        return cls(v_min=z, v_max=z, t_min=z, t_max=z, outside=np.zeros((0, len(BANDS))),
                   abs_dev=z, error_V=z, step=step)

    def head(self, n: int) -> IntervalEnvelope:
        """The first ``n`` intervals."""
        return replace(self, **{name: getattr(self, name)[:n] for name in _PER_INTERVAL})

    @staticmethod
    def concatenate(parts: list[IntervalEnvelope], step: float) -> IntervalEnvelope:
        """The intervals of ``parts``, in order."""
        if not parts:
            return IntervalEnvelope.empty(step)
        return IntervalEnvelope(
            **{name: np.concatenate([getattr(p, name) for p in parts])
               for name in _PER_INTERVAL}, step=step)


_PER_INTERVAL = tuple(f.name for f in fields(IntervalEnvelope) if f.name != "step")
"""The fields of :class:`IntervalEnvelope` with one entry per interval."""


RateFunction = Callable[[FloatArray, FloatArray, FloatArray], FloatArray]
"""dV_b/dt of every bus at states (nx × m), inputs (nu × m) and bus loads (nd × m), one
column a point (shape (n_b, m), or (m,) for one bus)."""


def worst_bus(envelopes: list[IntervalEnvelope], live: FloatArray) -> IntervalEnvelope:
    """The figures of a network, interval by interval, over its live buses.

    The lowest minimum and the highest maximum of any bus, the longest time any one bus spent
    outside each band, the mean ∫|V_b − V_ref| dt over the buses and the largest error.

    Parameters
    ----------
    envelopes
        One per bus, all over the same intervals.
    live
        1 where a bus is live on an interval, 0 where it is dead, shape ``(N, n_b)``; an
        interval with no live bus gets NaN.
    """
    n = envelopes[0].n
    live = np.asarray(live, dtype=bool)[:n]
    if len(envelopes) == 1:
        return envelopes[0]
    stack = {name: np.stack([getattr(e, name) for e in envelopes], axis=1)
             for name in _PER_INTERVAL}
    anyone = live.any(axis=1)
    v_min = np.where(live, stack["v_min"], np.inf)
    v_max = np.where(live, stack["v_max"], -np.inf)
    i_min, i_max = np.argmin(v_min, axis=1), np.argmax(v_max, axis=1)
    rows = np.arange(n)
    count = np.maximum(live.sum(axis=1), 1)
    nan = np.where(anyone, 1.0, np.nan)
    return IntervalEnvelope(
        v_min=v_min[rows, i_min] * nan, v_max=v_max[rows, i_max] * nan,
        t_min=stack["t_min"][rows, i_min], t_max=stack["t_max"][rows, i_max],
        outside=np.where(live[:, :, None], stack["outside"], 0.0).max(axis=1),
        abs_dev=np.where(live, stack["abs_dev"], 0.0).sum(axis=1) / count,
        error_V=np.where(live, stack["error_V"], 0.0).max(axis=1),
        step=envelopes[0].step)


class EnvelopeRecorder:
    """Collects the envelope grid of every integration segment and reduces it.

    It reduces a batch of sampling intervals at a time to an :class:`IntervalEnvelope`.

    dVo/dt at the grid points is evaluated at each reduction, in one call per plant model
    for the whole batch.

    Parameters
    ----------
    v_ref
        Reference voltage (V).
    step
        Envelope grid step (s), see :func:`envelope_step`.
    batch
        Intervals reduced together (bounds the memory held).
    buses
        The number of buses.
    levels
        The bands whose excursions to record on every bus (:mod:`shipgrid.excursions`).
    """

    def __init__(self, v_ref: float, step: float, batch: int = 50, buses: int = 1,
                 levels: Sequence[float] = ()) -> None:
        self.v_ref = v_ref
        self.step = step
        self.batch = batch
        self.buses = buses
        self.levels = tuple(sorted(set(levels)))
        self._excursions = [[Excursions.none(b, s) for b in self.levels for s in (1, -1)]
                            for _ in range(buses)]
        self._segments: list[tuple[int, FloatArray, FloatArray, FloatArray, FloatArray,
                                   RateFunction]] = []
        self._done: list[IntervalEnvelope] = [IntervalEnvelope.empty(step)] * buses
        self._n_pending = 0
        self._last_k = -1

    def add(self, k: int, t: FloatArray, states: FloatArray, u: FloatArray,
            loads: FloatArray, rate: RateFunction) -> None:
        """Record one segment of interval ``k``.

        Parameters
        ----------
        k
            The sampling interval.
        t
            Grid times (s), both ends of the segment included.
        states
            Plant states at ``t``, shape ``(len(t), nx)``.
        u
            The input held on the segment.
        loads
            The bus loads (W) at ``t`` (the segment's own: left limits at its end).
        rate
            dV_b/dt of every bus of the segment's plant model (one row a bus).
        """
        if k != self._last_k:
            if self._n_pending >= self.batch:
                self._flush()
            self._n_pending += 1
            self._last_k = k
        self._segments.append((k, t, states, u, loads, rate))

    def result(self) -> IntervalEnvelope:
        """The figures of the first bus on every interval recorded so far."""
        return self.results()[0]

    def results(self) -> list[IntervalEnvelope]:
        """The figures of every bus on every interval recorded so far.

        Reduces what is pending.
        """
        self._flush()
        return list(self._done)

    def excursions(self, until: float) -> tuple[tuple[Excursions, ...], ...]:
        """Per bus, the excursions beyond each recorded band (above, then below) to ``until``.

        Reduces what is pending; ``until`` in s.
        """
        self._flush()
        return tuple(tuple(e.until(until) for e in bus) for bus in self._excursions)

    def _flush(self) -> None:
        if not self._segments:
            return
        rates: dict[RateFunction, list[int]] = {}
        for i, seg in enumerate(self._segments):
            rates.setdefault(seg[5], []).append(i)  # bound methods: equal for one plant
        dvs: list[FloatArray] = [np.zeros(0)] * len(self._segments)
        for members in rates.values():
            segs = [self._segments[i] for i in members]
            x = np.vstack([s[2] for s in segs]).T
            u = np.hstack([np.repeat(s[3][:, None], len(s[1]), axis=1) for s in segs])
            d = np.hstack([s[4].T for s in segs])
            dv = segs[0][5](x, u, d).reshape(self.buses, -1)
            cuts = np.cumsum([len(s[1]) for s in segs])[:-1]
            for i, part in zip(members, np.split(dv, cuts, axis=1), strict=True):
                dvs[i] = part
        for b in range(self.buses):
            batch = [(s[0], s[1], s[2][:, b], dv[b]) for s, dv in zip(self._segments, dvs,
                                                                      strict=True)]
            env, exc = batch_envelope(batch, self.v_ref, self.step, self.levels)
            self._done[b] = IntervalEnvelope.concatenate([self._done[b], env], self.step)
            self._excursions[b] = join_all(self._excursions[b], exc)
        self._segments = []
        self._n_pending = 0


def _poly(c: FloatArray, s: FloatArray) -> FloatArray:
    return c[..., 0] + s * (c[..., 1] + s * (c[..., 2] + s * c[..., 3]))


def _poly_integral(c: FloatArray, s: FloatArray) -> FloatArray:
    return s * (c[..., 0] + s * (c[..., 1] / 2 + s * (c[..., 2] / 3 + s * c[..., 3] / 4)))


def _critical_points(c: FloatArray) -> FloatArray:
    """The roots of p′ inside (0, 1) of every interval, shape ``(n, 2)``, in increasing order.

    NaN where there is none (after the root there is, if one).
    """
    a, b, cc = 3 * c[:, 3], 2 * c[:, 2], c[:, 1]
    out = np.full((len(c), 2), np.nan)
    scale = np.abs(a) + np.abs(b) + np.abs(cc)
    quad = np.abs(a) > 1e-12 * scale
    disc = b * b - 4 * a * cc
    ok = quad & (disc >= 0)
    sq = np.sqrt(np.where(ok, disc, 0.0))
    # numerically stable roots of a s² + b s + c
    qq = -0.5 * (b + np.copysign(sq, b))
    with np.errstate(divide="ignore", invalid="ignore"):
        r1 = np.where(ok, qq / np.where(a == 0, 1.0, a), np.nan)
        r2 = np.where(ok & (qq != 0), cc / np.where(qq == 0, 1.0, qq), np.nan)
        lin = ~quad & (np.abs(b) > 1e-12 * scale)
        r1 = np.where(lin, -cc / np.where(b == 0, 1.0, b), r1)
    out[:, 0], out[:, 1] = r1, r2
    out[(out <= 0) | (out >= 1)] = np.nan
    lo, hi = out[:, 0], out[:, 1]
    return np.column_stack([np.fmin(lo, hi), np.where(np.isnan(lo) | np.isnan(hi), np.nan,
                                                      np.fmax(lo, hi))])


def _above(c: FloatArray, knots: FloatArray, level: float) -> tuple[FloatArray, FloatArray]:
    """Measure of {s ∈ [0, 1]: p(s) > level} and ∫ (p − level)₊ ds on every interval."""
    start, end, inside = _outside_parts(c, knots, level)
    q = c.copy()
    q[:, 0] -= level
    length = np.where(inside, end - start, 0.0)
    integral = np.where(inside, _poly_integral(q[:, None, :], end)
                        - _poly_integral(q[:, None, :], start), 0.0)
    return length.sum(axis=1), np.maximum(integral, 0.0).sum(axis=1)


def _outside_parts(c: FloatArray, knots: FloatArray, level: float
                   ) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
    """Where p(s) > level on each monotone piece: its start, its end (s) and whether any.

    ``knots`` (shape ``(n, 4)``: 0, the critical points, 1) split [0, 1] into pieces on
    which p is monotone, so each piece holds at most one crossing, found by Newton's method
    kept inside the crossing's bracket (a step that would leave it bisects instead; the
    bracket shrinks at every step). Shapes ``(n, 3)``.
    """
    q = c.copy()
    q[:, 0] -= level
    a, b = knots[:, :-1], knots[:, 1:]
    qa, qb = _poly(q[:, None, :], a), _poly(q[:, None, :], b)
    up_a, up_b = qa > 0, qb > 0
    cross = up_a != up_b
    root = np.where(cross, 0.5 * (a + b), a)
    if np.any(cross):
        idx = np.nonzero(cross)
        lo, hi = a[idx].copy(), b[idx].copy()
        qi = q[idx[0]]
        rising = ~up_a[idx]
        slope = qi[:, 1:] * [1.0, 2.0, 3.0]  # p′ = c1 + 2 c2 s + 3 c3 s²
        x = 0.5 * (lo + hi)
        for _ in range(_BISECTIONS):
            f = _poly(qi, x)
            go_lo = (f > 0) == rising  # the crossing lies below x
            hi = np.where(go_lo, x, hi)
            lo = np.where(go_lo, lo, x)
            df = slope[:, 0] + x * (slope[:, 1] + x * slope[:, 2])
            with np.errstate(divide="ignore", invalid="ignore"):
                newton = x - f / df
            nxt = np.where((newton > lo) & (newton < hi), newton, 0.5 * (lo + hi))
            done = np.all(np.abs(nxt - x) <= _ROOT_TOL)
            x = nxt
            if done:
                break
        root[idx] = x
    start = np.where(cross & ~up_a, root, a)
    end = np.where(cross & up_a, root, b)
    return start, end, up_a | up_b


def batch_envelope(segments: list[tuple[int, FloatArray, FloatArray, FloatArray]],
                   v_ref: float, step: float, levels: Sequence[float] = ()
                   ) -> tuple[IntervalEnvelope, list[Excursions]]:
    """Continuous-time figures of the Hermite interpolant of Vo, per sampling interval.

    Parameters
    ----------
    segments
        ``(k, t, v, dv)`` for each integration segment, k increasing by one from one
        interval to the next (an interval may have several segments): the grid times (s,
        both ends included), Vo (V) and dVo/dt (V/s) at them.
    v_ref
        Reference voltage (V).
    step
        Envelope grid step (s), recorded with the result.
    levels
        The bands b (fractions of V_ref) whose excursions to find
        (:mod:`shipgrid.excursions`).

    Returns
    -------
    The figures, and the excursions beyond each of ``levels`` above, then below
    (``[b₁ +, b₁ −, b₂ +, …]``).
    """
    ks = np.array([k for k, *_ in segments])
    t = np.concatenate([s[1] for s in segments])
    v = np.concatenate([s[2] for s in segments])
    dv = np.concatenate([s[3] for s in segments])
    sizes = np.array([len(s[1]) for s in segments])
    ends = np.cumsum(sizes)
    # grid intervals (i, i+1) inside a segment: every i except each segment's last point
    first = np.ones(len(t), bool)
    first[ends - 1] = False
    left = np.flatnonzero(first)
    seg_of = np.repeat(np.arange(len(segments)), sizes - 1)
    owner = ks[seg_of] - ks[0]
    h = t[left + 1] - t[left]
    m0, m1 = h * dv[left], h * dv[left + 1]
    dvv = v[left + 1] - v[left]
    c = np.column_stack([v[left], m0, 3 * dvv - 2 * m0 - m1, -2 * dvv + m0 + m1])
    crit = _critical_points(c)
    # 0, the critical points in increasing order (a missing one at 1), 1: in order already
    knots = np.column_stack([np.zeros(len(c)), np.nan_to_num(crit, nan=1.0), np.ones(len(c))])
    vals = _poly(c[:, None, :], knots)
    n = int(owner[-1]) + 1
    starts = np.flatnonzero(np.r_[True, owner[1:] != owner[:-1]])
    # each grid interval's extremes, over its knots
    lowest = np.minimum(np.minimum(vals[:, 0], vals[:, 1]), np.minimum(vals[:, 2], vals[:, 3]))
    highest = np.maximum(np.maximum(vals[:, 0], vals[:, 1]), np.maximum(vals[:, 2], vals[:, 3]))
    v_min = np.minimum.reduceat(lowest, starts)
    v_max = np.maximum.reduceat(highest, starts)
    t_min, t_max = np.empty(n), np.empty(n)
    for out, pick, best, arg in ((t_min, lowest, v_min, np.argmin),
                                 (t_max, highest, v_max, np.argmax)):
        hit = np.flatnonzero(pick == best[owner])
        first_hit = hit[np.r_[True, owner[hit][1:] != owner[hit][:-1]]]
        j = arg(vals[first_hit], axis=1)
        out[owner[first_hit]] = t[left[first_hit]] + knots[first_hit, j] * h[first_hit]
    # beyond each band, side by side, only on the grid intervals whose extremes go past it:
    # the time outside the bands of BANDS per sampling interval, and the excursions
    outside = np.zeros((n, len(BANDS)))
    peak = np.maximum(highest - v_ref, v_ref - lowest)
    excursions = []
    for band in sorted({*levels, *BANDS}):
        for side in (1, -1):
            level = v_ref * (1 + side * band)
            cand = np.flatnonzero(side * (highest if side > 0 else lowest) > side * level)
            lo, hi, inside = _outside_parts(side * c[cand], knots[cand], side * level)
            if band in BANDS:
                length = np.where(inside, hi - lo, 0.0).sum(axis=1) * h[cand]
                np.add.at(outside[:, BANDS.index(band)], owner[cand], length)
            if band in levels:
                t0 = t[left[cand]][:, None] + lo * h[cand, None]
                t1 = t[left[cand]][:, None] + hi * h[cand, None]
                excursions.append(from_pieces(band, side, t0, t1, inside, peak[cand]))
    # ∫|p − V_ref| = 2 ∫(p − V_ref)₊ − ∫(p − V_ref): the positive part is the whole integral
    # where p stays above V_ref, 0 where below, and found piece by piece where p crosses it
    net = _poly_integral(c, np.ones(len(c))) - v_ref
    pos = np.where(lowest >= v_ref, net, 0.0)
    cross = np.flatnonzero((lowest < v_ref) & (highest > v_ref))
    if cross.size:
        pos[cross] = _above(c[cross], knots[cross], v_ref)[1]
    abs_dev = np.add.reduceat(h * (2.0 * pos - net), starts)
    # p‴ = 6 c3 / h³ on each grid interval; Vo⁗ ≈ its jump to the next one / h
    d3 = 6.0 * c[:, 3] / h**3
    same = seg_of[1:] == seg_of[:-1]
    err = np.zeros(len(c))
    hh = np.maximum(h[:-1], h[1:])
    jump = np.where(same, np.abs(np.diff(d3)) / hh * hh**4 / 384.0, 0.0)
    err[:-1] = jump
    err[1:] = np.maximum(err[1:], jump)
    error = np.maximum.reduceat(err, starts)
    return IntervalEnvelope(v_min=v_min, v_max=v_max, t_min=t_min, t_max=t_max,
                            outside=outside, abs_dev=abs_dev, error_V=error,
                            step=step), excursions
