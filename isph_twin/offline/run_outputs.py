"""What ``isph-twin run`` adds around :func:`isph_twin.offline.runner.run_case`: the driving input
read from a bag. The runner itself stays free of ROS, MCAP and Rerun; a bag's forcing plugs into
it as a forcing, the recorders of :mod:`isph_twin.io.sinks` as sinks, and the stop on Ctrl-C /
SIGTERM is :class:`isph_twin.io.shutdown.GracefulExit`.

Forcing from a bag (no DDS): :func:`forcing_from_bag` reads ``/water_level`` and ``/inflow``
with :func:`isph_twin.io.bagio.read_forcing` and keeps the topic that drives the case
(:func:`driving_kind`: ``inflow`` for the vertical jet, ``seawall.forcing`` for the seawall).
Bag time is measured from the bag's first forcing sample (``t0_ns``); model time t is bag time
``start + t``; the samples become a :class:`isph_twin.twin.forcing.ForcingSeries`, the same
series the node fills from its subscriptions. A bag without the driving topic gives a warning
and a series without samples (the case keeps the constant input of its configuration), which
the summary records as well.

The recorders and viewers themselves (MCAP, Rerun) are :mod:`isph_twin.io.sinks`.
"""

import math
import os

import numpy as np

from isph_twin.io.sinks import BAG_RECORD
from isph_twin.io.sinks import TOPIC_OF
from isph_twin.twin.forcing import ForcingSeries


def driving_kind(cfg):
    """'inflow' or 'water_level' for a scour case configuration, else None."""
    if cfg.get('case') in ('vertical_jet', 'pipeline_scour'):
        return 'inflow'
    if cfg.get('case') == 'seawall_overflow':
        return cfg.get('seawall.forcing', 'water_level')
    return None


# ------------------------------------------------------------------------------------ forcing
def _bag_description(bag, kind, start, t0_ns, metadata):
    prov = dict(metadata.get(BAG_RECORD, {}))
    return {
        'bag': os.fspath(bag),
        'topic': None,
        'bag_start': float(start),
        't0_ns': int(t0_ns),
        'model_t0_ns': int(t0_ns) + int(round(start * 1e9)),
        'scale': prov.get('scale'),
        'datum': prov.get('datum'),
        'transfer': prov.get('transfer'),
        'time_origin': prov.get('time_origin'),
        'bag_metadata': {k: dict(v) for k, v in metadata.items()},
    }


def forcing_from_bag(path, kind, start=0.0, warn=None, factor=1.0):
    """(forcing, end): the ``kind`` samples of bag ``path`` shifted so that model time 0 is
    ``start`` seconds after the bag's first forcing sample, their values times ``factor`` (the
    parameter ``forcing.factor``) when they drive the case, and ``end``, the model time where
    the record of that topic ends (None when the bag lacks it: the forcing is then a
    :class:`isph_twin.twin.forcing.ForcingSeries` without samples, which changes nothing,
    and ``warn`` is called with the reason).

    The samples from the last one at or before ``start`` to the end of the record are kept (a
    run overshoots its duration by up to a step, so the end is not cut). BagError
    (isph_twin.io.bagio) for a bag that cannot be read; ValueError for a start at or past the end
    of the record.
    """
    from isph_twin.io.bagio import read_forcing
    if kind not in TOPIC_OF:
        raise ValueError(f'unknown forcing kind {kind!r}')
    if not (math.isfinite(start) and start >= 0.0):
        raise ValueError(f'the bag start must be a finite time >= 0 s, got {start!r}')
    f = read_forcing(path, warn=warn)
    info = _bag_description(path, kind, start, f.t0_ns, f.metadata)
    if kind == 'water_level':
        t, v = f.water_level_t, f.water_level
    else:
        t, v = f.inflow_t, f.inflow
    if len(t) == 0:
        other = 'inflow' if kind == 'water_level' else 'water_level'
        info['missing_topic'] = TOPIC_OF[kind]
        info['other_topic'] = TOPIC_OF[other]
        msg = (f'{os.fspath(path)} has no {TOPIC_OF[kind]} samples, which drive this case '
               f'({kind}); it has {TOPIC_OF[other]} only. The run keeps the constant input of '
               f'its configuration')
        if warn is not None:
            warn(msg)
        info['warning'] = msg
        return ForcingSeries(kind, source=info['bag'], info=info, factor=factor), None
    end = float(t[-1]) - start
    if end <= 0.0:
        raise ValueError(f'--bag-start {start:g} s is at or past the end of {TOPIC_OF[kind]} in '
                         f'{os.fspath(path)} ({float(t[-1]):g} s after its first sample)')
    lo = max(0, int(np.searchsorted(t, start, side='right')) - 1)
    info['topic'] = TOPIC_OF[kind]
    info['record_samples'] = int(t.size)
    info['record_end'] = float(t[-1])
    info['frame_ids'] = sorted(f.frame_ids)
    return ForcingSeries.from_record(kind, t[lo:] - start, v[lo:], source=info['bag'],
                                     info=info, factor=factor), end
