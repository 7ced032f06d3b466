"""Would a sub-grid onset criterion bring the pipeline case into Mao's band? Open a tunnel under
the pipe by hand after the current's ramp and watch whether the resolved flow deepens it.

    .venv/bin/python scripts/pipeline_tunnel_experiment.py --rows 3 --open 1.5 --duration 8

The sand sites under the pipe (in the top ``--rows`` rows of each column within one radius
of it) become suspended grains; ``--into-stream`` swaps each with a water particle 0.15 m
downstream at mid-depth (the tunnel's sand carried away), ``--keep-free`` keeps the opened
sites free of deposits while the run lasts (a tunnel held open). Every 0.5 s it prints S/D,
the largest u_t/u_bc over the surface grains within 2 D of the pipe, its mean (over the
surface grains and steps of the last 0.5 s) under the pipe and in its lee (R to 2 D
downstream), and the bed's counters. The case's own onset (``pipeline.onset``) is switched
off: the tunnel opened here stands in for it.
"""

import argparse
import time

import numpy as np

import isph_twin  # noqa: F401  (thread-runtime defaults before numpy is imported)
from isph_twin import cases
from isph_twin import params
from isph_twin.cli import parse_set
from isph_twin.core import sand as sandmod
from isph_twin.core import sph


def open_tunnel(case, rows, into_stream, keep_free):
    """Turn the top ``rows`` sand sites under the pipe into suspended grains; returns how
    many."""
    bed, st = case.bed, case.model.state
    occ, site = bed._grid()
    heights = bed._heights(occ)
    r = 0.5 * case.D
    n = 0
    for ix in range(bed.ncol):
        x = bed.x0 + (ix + 0.5) * bed.dx
        if abs(x) >= r:
            continue
        for k in range(rows):
            iz = heights[ix] - 1 - k
            if iz < 0 or site[ix, iz] < 0:
                continue
            i = site[ix, iz]
            st.kind[i] = sph.SUSPENDED
            st.eps[i] = 1.0
            if into_stream:
                d2 = (st.pos[:, 0] - x - 0.15) ** 2 + (st.pos[:, 1] - 0.5 * case.Hw) ** 2
                j = int(np.argmin(np.where(st.kind == sph.FLUID, d2, np.inf)))
                st.pos[[i, j]] = st.pos[[j, i]]
                st.vel[i] = st.vel[j]
            if keep_free:
                bed.blocked[ix, iz] = True
            n += 1
    return n


def near_pipe_ratios(case):
    """u_t / u_bc of the surface grains within 2 D of the pipe (as the bed samples it), with
    their x [m]."""
    bed, st, m = case.bed, case.model.state, case.model
    occ, site = bed._grid()
    solid = occ | bed.blocked
    ix, iz = np.nonzero(bed._surface_sites(solid) & (site >= 0))
    x = bed.x0 + (ix + 0.5) * bed.dx
    keep = np.abs(x) < 2.0 * case.D
    ix, iz, x = ix[keep], iz[keep], x[keep]
    if ix.size == 0:
        return x, np.zeros(0)
    nrm, theta = sandmod._normals_at(solid, ix.astype(np.int64), iz.astype(np.int64),
                                     bed._gx, bed._gz, bed.dx * bed.dx)
    idx = site[ix, iz]
    u = np.zeros((idx.size, 2))
    wsum = np.zeros(idx.size)
    zs = np.zeros(idx.size)
    sandmod.sample_velocity(idx, nrm, st.pos, st.vel, st.kind, m._start, m._nbr, bed.h, u,
                            wsum, zs)
    factor = bed.log_factor(zs - 0.5 * bed.dx)
    r = np.zeros(idx.size)
    for k in range(idx.size):
        if wsum[k] > 0.0:
            ut, ubc = sandmod._threshold_one(nrm[k, 0], nrm[k, 1], u[k, 0], u[k, 1], theta[k],
                                             bed._crit)
            r[k] = ut * factor[k] / max(ubc, 1e-12)
    return x, r


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--config', default='config/pipeline_scour.yaml')
    ap.add_argument('--rows', type=int, default=3, help='rows of sand opened under the pipe')
    ap.add_argument('--open', type=float, default=1.5, help='time the tunnel opens [s]')
    ap.add_argument('--duration', type=float, default=8.0, help='simulated time [s]')
    ap.add_argument('--into-stream', action='store_true',
                    help='carry the tunnel sand into the stream 0.15 m downstream')
    ap.add_argument('--keep-free', action='store_true',
                    help='keep the opened sites free of deposits')
    ap.add_argument('--set', action='append', default=[], metavar='KEY=VALUE',
                    help='override a parameter (as isph-twin run --set), e.g. '
                    'sand.pickup_coefficient=0.0033')
    args = ap.parse_args(argv)
    cfg = params.load_config(args.config)
    cfg['pipeline.onset'] = 'none'          # the tunnel is opened by hand here
    for item in args.set:
        name, value = parse_set(item)
        cfg[name] = value
    case = cases.build('pipeline_scour', params.validate(cfg))
    opened = False
    t0 = time.perf_counter()
    next_out = 0.0
    top = 0.0
    under, lee = [], []
    while case.t < args.duration:
        if not opened and case.t >= args.open:
            n = open_tunnel(case, args.rows, args.into_stream, args.keep_free)
            print(f'opened {n} sites at t = {case.t:.3f} s', flush=True)
            opened = True
        case.step()
        x, r = near_pipe_ratios(case)
        if r.size:
            top = max(top, float(r.max()))
            R = 0.5 * case.D
            under.extend(r[np.abs(x) < R])
            lee.extend(r[(x > R) & (x < 2.0 * case.D)])
        if case.t >= next_out:
            o = case.observe()
            print(f't {case.t:6.2f} S/D {o["S_over_D"]:.3f} x_S {o["x_at_S"]:+.3f} '
                  f'u_t/u_bc near the pipe: max {top:.2f}, mean under it '
                  f'{np.mean(under) if under else 0.0:.2f}, in its lee (R..2D) '
                  f'{np.mean(lee) if lee else 0.0:.2f}; suspended {case.bed.n_suspended()} '
                  f'{case.bed.counts} wall {time.perf_counter() - t0:.0f} s', flush=True)
            next_out += 0.5
            top = 0.0
            under, lee = [], []


if __name__ == '__main__':
    main()
