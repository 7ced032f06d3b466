#!/usr/bin/env python3
"""Scour below a pipeline against Mao (1986), from the output folders of
``isph-twin run pipeline_scour`` runs (issue 14).

For each run (``--run LABEL=DIR``, repeatable): S/D(t) from its series.csv with Mao's measured
S/D and the +-20 % band, and the bed profiles it wrote at 11, 18 and 25 s (profile_<t>s.csv);
prints the comparison block of its summary.json. Writes one PNG.

    .venv/bin/isph-twin run pipeline_scour --out out/pipeline
    .venv/bin/python scripts/pipeline_scour_figure.py --run 'D/dx = 10=out/pipeline' \\
        [--out docs/pipeline_scour.png]
"""

import argparse
import csv
import json
import os

import numpy as np

from isph_twin.cases import validation_data

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
D = 0.05


def _series(folder):
    with open(os.path.join(folder, 'series.csv'), newline='') as f:
        rows = list(csv.DictReader(f))
    return (np.array([float(r['t']) for r in rows]),
            np.array([float(r['S_over_D']) for r in rows]))


def _profile(folder, t):
    path = os.path.join(folder, f'profile_{t:g}s.csv')
    if not os.path.exists(path):
        return None
    d = np.loadtxt(path, delimiter=',', skiprows=1, ndmin=2)
    return d[:, 0], d[:, 2]


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--run', action='append', required=True, metavar='LABEL=DIR')
    ap.add_argument('--out', default=os.path.join(ROOT, 'docs', 'pipeline_scour.png'))
    args = ap.parse_args()
    runs = []
    for item in args.run:
        label, _, folder = item.rpartition('=')
        if not label or not os.path.isdir(folder):
            ap.error(f'--run {item!r}: expected LABEL=DIR with an existing folder')
        runs.append((label, folder))

    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig = plt.figure(figsize=(12.0, 5.5))
    ax = fig.add_subplot(1, 2, 1)
    tm, sm = validation_data.load('mao1986')
    ax.fill_between(np.sort(tm), 0.8 * sm[np.argsort(tm)], 1.2 * sm[np.argsort(tm)],
                    color='0.85', label='measured +-20 %')
    ax.plot(tm, sm, 'ko', mfc='none', ms=4, label=validation_data.label('mao1986'))
    bx = fig.add_subplot(1, 2, 2)
    for k, (label, folder) in enumerate(runs):
        t, s = _series(folder)
        ax.plot(t, s, f'C{k}-', label=label)
        with open(os.path.join(folder, 'summary.json')) as f:
            summ = json.load(f)
        print(f'{label}: {summ["status"]}; {json.dumps(summ.get("validation"))}')
        for t_p, ls in zip((11.0, 18.0, 25.0), (':', '--', '-')):
            prof = _profile(folder, t_p)
            if prof is not None:
                bx.step(prof[0] / D, prof[1] / D, where='mid', color=f'C{k}', ls=ls, lw=1,
                        label=f'{label}, t = {t_p:g} s')
    ax.set_xlabel('t [s]')
    ax.set_ylabel('S/D')
    ax.set_title('maximum scour depth below the pipe')
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize='small')
    circle = np.linspace(0.0, 2.0 * np.pi, 73)
    bx.plot(0.5 * np.cos(circle), 0.5 + 0.5 * np.sin(circle), 'k-', lw=1)
    bx.set_xlim(-4.0, 8.0)
    bx.set_ylim(-1.5, 1.2)
    bx.set_aspect('equal')
    bx.set_xlabel('x/D')
    bx.set_ylabel('bed z/D')
    bx.set_title('bed profiles (Mao measured them at 11, 18, 25 s)')
    bx.grid(True, alpha=0.3)
    bx.legend(fontsize='xx-small', loc='upper center', bbox_to_anchor=(0.5, -0.22), ncol=2)
    fig.tight_layout()
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    fig.savefig(args.out, dpi=90)
    print(f'wrote {args.out}')


if __name__ == '__main__':
    main()
