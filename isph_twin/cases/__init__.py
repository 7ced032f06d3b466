"""Named cases: each builds a model (:class:`isph_twin.core.solver.ISPH`) from a flat parameter
dict and knows which quantities to record. Registry: :data:`CASES`."""

from .basic import Case
from .basic import dam_break
from .basic import hydrostatic
from .basic import poiseuille
from .basic import seepage
from .basic import taylor_green
from .scour import pipeline_scour
from .scour import seawall_overflow
from .scour import vertical_jet

CASES = {
    'dam_break': dam_break,
    'hydrostatic': hydrostatic,
    'poiseuille': poiseuille,
    'seepage': seepage,
    'taylor_green': taylor_green,
    'vertical_jet': vertical_jet,
    'seawall_overflow': seawall_overflow,
    'pipeline_scour': pipeline_scour,
}


def build(name, cfg):
    """Build case ``name`` with parameters ``cfg`` (flat dict, see isph_twin.params)."""
    if name not in CASES:
        raise ValueError(f'unknown case {name!r}; known: {sorted(CASES)}')
    return CASES[name](cfg)


__all__ = ['CASES', 'Case', 'build']
