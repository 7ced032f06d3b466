"""Measured reference data shipped with the package (``isph_twin/data/``, provenance in its
README.md): dam-break surge-front positions digitized from Martin & Moyce (1952) and
Koshizuka & Oka (1996); the maximum scour depth below a pipeline, S/D against t [s], of Mao
(1986); the dam-break wall pressure p/(rho g H) against T = t sqrt(g/H) of Lobovsky et al.
(2014).

>>> T, Z = load('martin_moyce_a2.25in')   # T = t sqrt(2g/a), Z = x_front/a
"""

from importlib import resources

import numpy as np

# short name -> (file in isph_twin/data, legend label)
DATASETS = {
    'martin_moyce_a2.25in': ('martin_moyce1952_n2_2_a2.25in.txt',
                             'Martin & Moyce 1952, a = 2.25 in'),
    'martin_moyce_a1.125in': ('martin_moyce1952_n2_2_a1.125in.txt',
                              'Martin & Moyce 1952, a = 1.125 in'),
    'koshizuka_oka1996': ('koshizuka_oka1996_experiment_surge_front.txt',
                          'Koshizuka & Oka 1996 (experiment)'),
    'mao1986': ('mao1986_pipeline_max_scour_depth.txt', 'Mao 1986 (experiment)'),
    'lobovsky_p3': ('lobovsky2014_H300_P3_z30mm.txt', 'Lobovsky et al. 2014, P3 (z = 30 mm)'),
    'lobovsky_p4': ('lobovsky2014_H300_P4_z80mm.txt', 'Lobovsky et al. 2014, P4 (z = 80 mm)'),
}
# what each data set measures
KINDS = {'martin_moyce_a2.25in': 'surge_front', 'martin_moyce_a1.125in': 'surge_front',
         'koshizuka_oka1996': 'surge_front', 'mao1986': 'pipeline_scour',
         'lobovsky_p3': 'wall_pressure', 'lobovsky_p4': 'wall_pressure'}


def names(kind=None):
    """Short names accepted by :func:`load` (of one ``kind`` of :data:`KINDS`: surge_front,
    pipeline_scour, wall_pressure)."""
    return [n for n in DATASETS if kind is None or KINDS[n] == kind]


def _filename(name):
    if name in DATASETS:
        return DATASETS[name][0]
    for fname, _ in DATASETS.values():
        if name in (fname, fname[:-len('.txt')]):
            return fname
    raise KeyError(f'unknown data set {name!r}; known: {names()}')


def label(name):
    """Legend label of a data set."""
    fname = _filename(name)
    return next(lab for f, lab in DATASETS.values() if f == fname)


def path(name):
    """A traversable for the data file (use ``resources.as_file`` for a real path)."""
    return resources.files('isph_twin') / 'data' / _filename(name)


def load(name):
    """Return the ``(T, Z)`` arrays of data set ``name`` (a short name or the file name)."""
    with path(name).open('r', encoding='utf-8') as f:
        # whitespace or comma separated (the Mao file is "t, S/D")
        data = np.loadtxt((line.replace(',', ' ') for line in f), comments='#', ndmin=2)
    return data[:, 0].copy(), data[:, 1].copy()
