#!/usr/bin/env python3
"""Wall load, exit gradient and scour side by side over a seawall run (issue 16), from the
output folder of ``isph-twin run seawall_overflow``: the horizontal force on the seawall per
metre (landward +; its sea side hydrostatic from the input level, its land side from the
particles), the moment about the landward toe, the exit gradient at the bed surface with the
critical gradient i_c and the piping safety factor, and the maximum scour depth with the sea
level, against time, from its series.csv; the maxima from its summary.json. Writes one PNG.

    .venv/bin/isph-twin run seawall_overflow --config config/seawall_overflow_twin.yaml \\
        --bag bags/kamaishi_2011 --bag-start 1465 --duration 30 --out out/kamaishi
    .venv/bin/python scripts/loads_figure.py out/kamaishi [--out docs/kamaishi_loads.png]
"""

import argparse
import csv
import json
import os

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _series(folder):
    with open(os.path.join(folder, 'series.csv'), newline='') as f:
        rows = list(csv.DictReader(f))
    return {k: np.array([float(r[k]) if r[k] not in ('', 'None') else np.nan for r in rows])
            for k in rows[0]}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('run', help='output folder of isph-twin run seawall_overflow')
    ap.add_argument('--out', default=os.path.join(ROOT, 'docs', 'kamaishi_loads.png'))
    args = ap.parse_args()
    s = _series(args.run)
    with open(os.path.join(args.run, 'summary.json')) as f:
        summary = json.load(f)
    for k in ('seawall_fx', 'exit_gradient', 'max_depth'):
        if k not in s:
            raise SystemExit(f'{args.run}/series.csv has no {k} column (not a seawall run of '
                             'this version?)')
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    fig = Figure(figsize=(13.0, 4.2), dpi=110)
    FigureCanvasAgg(fig)
    t = s['t']
    ax = fig.add_subplot(1, 3, 1)
    ax.plot(t, s['seawall_fx'] / 1e3, 'k-', label='net, x landward')
    ax.plot(t, s['seawall_fx_sea'] / 1e3, 'C0--', label='sea side (hydrostatic, input level)')
    ax.plot(t, -s['seawall_fx_land'] / 1e3, 'C3:', label='land side (particles), seaward')
    ax2 = ax.twinx()
    ax2.plot(t, s['seawall_moment'] / 1e3, 'C2-', lw=0.8, alpha=0.7)
    ax2.set_ylabel('moment about the landward toe [kN m/m]', color='C2')
    ax.set_xlabel('t [s]')
    ax.set_ylabel('horizontal force [kN/m]')
    ax.set_title('load on the seawall (per metre)')
    ax.grid(True, alpha=0.3)
    ax.legend(loc='lower right', fontsize='x-small')
    ax = fig.add_subplot(1, 3, 2)
    ic = summary.get('loads', {}).get('i_crit')
    ax.plot(t, s['exit_gradient'], 'C1-', label='exit gradient i_exit (max over the bed)')
    if ic is not None:
        ax.axhline(ic, color='k', ls='--', lw=1, label=f'i_c = {ic:.2f}')
    ax.set_xlabel('t [s]')
    ax.set_ylabel('upward hydraulic gradient [-]')
    ax.set_title('seepage: exit gradient')
    ax.grid(True, alpha=0.3)
    ax2 = ax.twinx()
    ax2.semilogy(t, s['piping_safety_factor'], 'C4-', lw=0.8, alpha=0.7)
    ax2.set_ylabel('piping safety factor i_c / i_exit (cap 100)', color='C4')
    ax.legend(loc='upper left', fontsize='x-small')
    ax = fig.add_subplot(1, 3, 3)
    ax.plot(t, s['max_depth'], 'C3-', label='maximum scour depth')
    ax.set_xlabel('t [s]')
    ax.set_ylabel('scour depth [m]')
    ax.set_title('scour behind the seawall')
    ax.grid(True, alpha=0.3)
    ax2 = ax.twinx()
    ax2.plot(t, s['drive'], 'C0-', lw=0.8, alpha=0.7)
    ax2.set_ylabel('sea level [m above the landward ground]', color='C0')
    fig.tight_layout()
    fig.savefig(args.out)
    loads = summary.get('loads', {})
    for k in ('seawall_fx', 'seawall_moment', 'exit_gradient'):
        if k in loads:
            print(f'{k}: max {loads[k]["max"]:.4g} at t = {loads[k]["t_at_max"]:.3g} s')
    if 'piping_safety_factor' in loads:
        p = loads['piping_safety_factor']
        print(f'piping_safety_factor: min {p["min"]:.4g} at t = {p["t_at_min"]:.3g} s')
    sc = summary.get('scour', {})
    print(f'max scour depth {sc.get("max_depth")} m at x = {sc.get("x_at_max")} m; status '
          f'{summary.get("status")}; wrote {args.out}')


if __name__ == '__main__':
    main()
