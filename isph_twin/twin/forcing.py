"""The driving input of a twin over time: one :class:`ForcingSeries` for a recorded window
(a bag read offline) and for a live stream (the node), and the one check of an input value.

A series holds samples (t_ns, value) of a water level (one component [m]) or of an inflow
velocity (three components [m/s]) on an integer-nanosecond time axis; its value at a time is
the linear interpolation of the samples around it, the first value before the first sample and
the newest after the newest, times ``factor`` (the parameter ``forcing.factor``: the one place
where a recorded or streamed input is scaled, e.g. for the uncertainty of a bag's transfer).
Model time t [s] is ``t0_ns + t`` on that axis. A live series is
fed sample by sample (:meth:`ForcingSeries.add`, :meth:`ForcingSeries.prune`,
:meth:`ForcingSeries.restart`); a recorded one is built at once
(:meth:`ForcingSeries.from_record`). :meth:`ForcingSeries.apply` sets the input of a twin or a
case for model time t. :func:`check_input` says whether a value may drive a twin, without
applying it.

Plain Python and numpy; no ROS, MCAP or Rerun.
"""

import bisect
import math

import numpy as np

KINDS = ('inflow', 'water_level')
COMPONENTS = {'inflow': 3, 'water_level': 1}
MAX_LEVEL = 100.0           # [m] a water level beyond +-100 m of the model datum is refused
NS_PER_S = 1_000_000_000


class InputRejected(ValueError):
    """An input sample was refused; ``what`` is the check that failed (for counting and
    throttling: 'stamp', 'frame', 'finite', 'range', ...)."""

    def __init__(self, what, reason):
        super().__init__(reason)
        self.what = what


def check_input(kind, values):
    """The input ``values`` (a sequence of 1 or 3 numbers) as a float tuple if it may drive a
    twin of this kind; ValueError naming the reason otherwise (nothing is applied)."""
    if kind not in KINDS:
        raise ValueError(f'forcing kind must be inflow or water_level, not {kind!r}')
    values = tuple(values)
    for x in values:
        try:
            ok = not isinstance(x, bool) and isinstance(x, (int, float)) and math.isfinite(x)
        except OverflowError:           # an int beyond the float range
            ok = False
        if not ok:
            raise ValueError(f'not a finite number: {x!r}'[:100])
    v = tuple(float(x) for x in values)
    if len(v) != COMPONENTS[kind]:
        raise ValueError(f'{kind} has {COMPONENTS[kind]} component(s), got {len(v)}')
    if kind == 'water_level' and abs(v[0]) > MAX_LEVEL:
        raise ValueError(f'water level {v[0]} m is outside +-{MAX_LEVEL:g} m')
    return v


class ForcingSeries:
    """Samples of one driving input, oldest first; at most ``maxlen`` (older ones are dropped;
    None: no limit). ``t0_ns``: the input time of model time 0. ``source`` and ``info`` are
    reported by :meth:`describe` (where the samples came from). ``factor``: every value read
    from the series (:meth:`at`, :meth:`value_at`, :meth:`apply`) is the interpolated sample
    times this factor; the samples themselves are kept as recorded."""

    def __init__(self, kind, maxlen=None, t0_ns=0, source=None, info=None, factor=1.0):
        if kind not in KINDS:
            raise ValueError(f'forcing kind must be inflow or water_level, not {kind!r}')
        if maxlen is not None and maxlen < 2:
            raise ValueError('ForcingSeries needs room for at least 2 samples')
        factor = float(factor)
        if not (math.isfinite(factor) and factor > 0.0):
            raise ValueError(f'forcing factor must be a finite number > 0, got {factor!r}')
        self.kind = kind
        self.factor = factor
        self.maxlen = maxlen
        self.t0_ns = int(t0_ns)
        self.source = source
        self.info = dict(info or {})
        self.dropped = 0            # non-finite samples left out of a record
        self._t = []
        self._v = []

    @classmethod
    def from_record(cls, kind, times, values, source=None, info=None, factor=1.0):
        """A series from recorded arrays: ``times`` [s of model time], ``values`` (n,) for a
        water level or (n, 3) for an inflow; ``factor`` as in the class. Non-finite samples
        are left out (counted in ``dropped``); ValueError when none is left, for mismatched
        sizes or times that go backwards."""
        t = np.asarray(times, float)
        v = np.asarray(values, float)
        v = v.reshape(-1, 3) if kind == 'inflow' else v.reshape(-1, 1)
        if t.ndim != 1 or t.size == 0 or t.size != v.shape[0]:
            raise ValueError('forcing needs as many values as times (at least one)')
        ok = np.isfinite(t) & np.isfinite(v).all(axis=1)
        if not ok.any():
            raise ValueError('forcing has no finite samples')
        t, v = t[ok], v[ok]
        if np.any(np.diff(t) < 0.0):
            raise ValueError('forcing times must not go backwards')
        series = cls(kind, source=source, info=info, factor=factor)
        series.dropped = int(np.count_nonzero(~ok))
        series._t = [int(round(x * NS_PER_S)) for x in t]
        series._v = [tuple(float(c) for c in row) for row in v]
        return series

    def __len__(self):
        return len(self._t)

    def add(self, t_ns, value):
        """Append a sample; one at the newest stamp replaces it; InputRejected('stamp') for a
        stamp before the newest, ValueError for a value with another number of components."""
        value = tuple(float(v) for v in value)
        if self._t:
            if len(value) != len(self._v[-1]):
                raise ValueError(f'sample has {len(value)} components, expected '
                                 f'{len(self._v[-1])}')
            if t_ns < self._t[-1]:
                raise InputRejected('stamp', 'stamp goes backwards')
            if t_ns == self._t[-1]:
                self._v[-1] = value
                return
        self._t.append(int(t_ns))
        self._v.append(value)
        if self.maxlen is not None and len(self._t) > self.maxlen:
            del self._t[0], self._v[0]

    @property
    def newest(self):
        """(t_ns, value) of the newest sample as recorded (no factor), or None."""
        return (self._t[-1], self._v[-1]) if self._t else None

    def at(self, t_ns):
        """The input (a tuple) at ``t_ns`` on the input axis, times ``factor``, or None
        without samples."""
        if not self._t:
            return None
        i = bisect.bisect_right(self._t, t_ns)
        if i == 0:
            v = self._v[0]
        elif i == len(self._t):
            v = self._v[-1]
        else:
            ta, tb = self._t[i - 1], self._t[i]
            w = (t_ns - ta) / (tb - ta)
            v = tuple(a + w * (b - a) for a, b in zip(self._v[i - 1], self._v[i]))
        if self.factor == 1.0:
            return v
        return tuple(self.factor * c for c in v)

    def value_at(self, t):
        """The input at model time ``t`` [s]: a float (water level) or a 3-tuple (inflow);
        None without samples."""
        v = self.at(self.t0_ns + int(round(t * NS_PER_S)))
        if v is None:
            return None
        return v if self.kind == 'inflow' else v[0]

    def apply(self, target, t):
        """Set the input of ``target`` (a Twin or a case: ``forcing_kind``, ``set_inflow``,
        ``set_water_level``) for model time ``t``, if this kind drives it and there are
        samples; ValueError (from :func:`check_input`) for a value it may not take."""
        if target.forcing_kind != self.kind or not self._t:
            return
        v = check_input(self.kind, self.at(self.t0_ns + int(round(t * NS_PER_S))))
        if self.kind == 'inflow':
            target.set_inflow(*v)
        else:
            target.set_water_level(v[0])

    def prune(self, t_ns):
        """Drop samples no longer needed for times >= ``t_ns`` (keeps the one at or before)."""
        i = bisect.bisect_right(self._t, t_ns) - 1
        if i > 0:
            del self._t[:i], self._v[:i]

    def restart(self):
        """Keep only the newest sample (after a reset: it is held until the next one)."""
        del self._t[:-1], self._v[:-1]

    def describe(self):
        """Kind, sample count, first and last sample [s of model time], dropped samples, the
        factor on the values, source and ``info``."""
        doc = {'kind': self.kind, 'samples': len(self._t), 'factor': self.factor,
               't_first': (self._t[0] - self.t0_ns) / NS_PER_S if self._t else None,
               't_last': (self._t[-1] - self.t0_ns) / NS_PER_S if self._t else None,
               'dropped_non_finite': self.dropped, 'source': self.source}
        doc.update(self.info)
        return doc
