"""Input flood (issue 7 section 4): the driving input (the jet's inflow; the seawall's
water_level goes the same way through the node) at 2 kHz into the node (coarse vertical jet,
own process, ROS_DOMAIN_ID 45, localhost discovery, realtime pacing). CI floods for 10 s; the
60-s version is the same test with ISPH_TWIN_LONG=1 (or ISPH_TWIN_FLOOD_SECONDS=60 for the
first), or ``python test/test_node_flood.py --seconds 60`` (prints the figures as JSON).

The model idles (inflow 0: see INFLOW). Checked: the node's resident memory (VmRSS of its
process, /proc/PID/status) grows by less than 64 MB over the flood; diagnostics keep coming
(no gap over 2 s at 4 Hz); the model's lag behind the input clock stays under 1 s; every
sample the node took is counted once (accepted = forcing samples offered; none rejected;
inbox drops counted), and it took at least a quarter of what was sent (the rest is dropped by
DDS's keep-last queue, best effort, as designed: the executor took 43 % of 2 kHz in 10 s and
52 % in 60 s here, while another job loaded both cores).

Measured (60 s, 2 kHz, this machine): 120000 sent, 61968 accepted, 0 rejected, 0 dropped from
the inbox; RSS 207.8 -> 208.4 MB; largest gap between diagnostics 0.61 s; lag at most 0.41 s,
0.008 s at the end.
"""

import json
import os
import sys
import time

import pytest

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import node_client as nc  # noqa: E402

DOMAIN = 45
RATE_HZ = 2000.0
# No flow: the model idles (cheap steps of idle_interval), so the lag measures the node's input
# handling under the flood, not the solver's speed. With the jet on (-0.5 m/s) the lag is the
# solver's: 10.9 s after 10 s at 2 kHz, 10.8 s at 20 Hz on this machine (coarse jet at a
# real-time factor of about 0.04 with the current core), so the flood does not slow it.
INFLOW = 0.0


def rss_mb(pid):
    with open(f'/proc/{pid}/status', encoding='ascii') as f:
        for line in f:
            if line.startswith('VmRSS:'):
                return int(line.split()[1]) / 1024.0
    raise RuntimeError('no VmRSS')


def flood(seconds, tmp_dir, rate_hz=RATE_HZ):
    """Run the flood; returns the figures (a dict)."""
    cfg = dict(nc.COARSE_JET)
    cfg.update({'node.diagnostics_rate': 4.0, 'node.pacing': 'realtime',
                'node.lag_warn': 1000.0, 'node.particles_rate': 1.0})
    path = nc.write_params_file(os.path.join(tmp_dir, 'jet.yaml'), cfg)
    client = nc.Client(DOMAIN, name='flood_client')
    proc = nc.NodeProcess(['--config', path], DOMAIN, os.path.join(tmp_dir, 'node.log'))
    fig = {'rate_hz': rate_hz, 'seconds': seconds}
    try:
        client.spin_until(lambda: client.count('particles'), 90, what='first outputs',
                          proc=proc)
        # warm-up: 1 s at 20 Hz, so that the model runs and numba has compiled
        tick = nc.Ticker(0.05, lambda: client.inflow(INFLOW))
        client.spin_until(lambda: (client.diagnostics() or (0, 0, {}))[2].get('state')
                          == 'running' and client.count('scour_depth') > 3, 60, tick=tick,
                          what='running', proc=proc)
        rss0 = rss_mb(proc.proc.pid)
        acc0 = int(client.diagnostics()[2]['accepted_inputs'])
        n_diag0 = client.count('/diagnostics')
        t0 = time.monotonic()
        sent = 0
        lags, arrivals = [], []
        while True:
            now = time.monotonic()
            if now - t0 >= seconds:
                break
            due = int((now - t0) * rate_hz) + 1
            while sent < due:
                client.inflow(INFLOW)
                sent += 1
            client.executor.spin_once(timeout_sec=0.0)
            with client._lock:
                new = client.msgs['/diagnostics'][n_diag0 + len(arrivals):]
            for t_arr, _ in new:
                arrivals.append(t_arr)
                d = client.diagnostics()
                if d is not None and d[2]['lag_clock'] != 'nan':
                    lags.append(float(d[2]['lag_clock']))
            if proc.proc.poll() is not None:
                raise AssertionError(f'node exited during the flood:\n{proc.output()[-4000:]}')
        wall = time.monotonic() - t0
        rss1 = rss_mb(proc.proc.pid)
        # let the last diagnostics report the counts
        t_end = time.monotonic()
        client.spin_until(lambda: client.msgs['/diagnostics'][-1][0] > t_end + 0.3, 20,
                          what='final diagnostics', proc=proc)
        values = client.diagnostics()[2]
        gaps = [b - a for a, b in zip([t0] + arrivals, arrivals + [t_end])]
        fig.update({
            'sent': sent, 'sent_rate_hz': sent / wall,
            'accepted': int(values['accepted_inputs']) - acc0,
            'rejected': int(values['rejected_inputs']),
            'dropped_inbox': int(values['dropped_inputs']),
            'rss_before_mb': round(rss0, 1), 'rss_after_mb': round(rss1, 1),
            'rss_growth_mb': round(rss1 - rss0, 1),
            'diagnostics': len(arrivals), 'max_diagnostics_gap_s': round(max(gaps), 3),
            'max_lag_s': round(max(lags), 3) if lags else None,
            'final_lag_s': round(lags[-1], 3) if lags else None,
            'sim_time': float(values['sim_time']), 'state': values['state'],
            'real_time_factor_last': values['real_time_factor'],
        })
    finally:
        code = proc.stop()
        client.close()
    fig['exit_code'] = code
    return fig


def check(fig):
    assert fig['exit_code'] == 0
    assert fig['state'] == 'running'
    assert fig['rss_growth_mb'] < 64.0, fig
    assert fig['max_diagnostics_gap_s'] < 2.0, fig
    assert fig['max_lag_s'] is not None and fig['max_lag_s'] < 1.0, fig
    assert fig['rejected'] == 0, fig
    assert fig['sent'] >= 0.9 * fig['rate_hz'] * fig['seconds'], fig
    # (+ 20: warm-up samples that arrived after the diagnostics read at the start)
    assert 0.25 * fig['sent'] <= fig['accepted'] <= fig['sent'] + 20, fig


def test_input_flood_2khz(tmp_path):
    seconds = float(os.environ.get('ISPH_TWIN_FLOOD_SECONDS', '10'))
    fig = flood(seconds, str(tmp_path))
    print(json.dumps(fig))
    check(fig)


@pytest.mark.skipif(os.environ.get('ISPH_TWIN_LONG') != '1',
                    reason='60-s flood: set ISPH_TWIN_LONG=1')
def test_input_flood_2khz_60s(tmp_path):
    fig = flood(60.0, str(tmp_path))
    print(json.dumps(fig))
    check(fig)


if __name__ == '__main__':
    import argparse
    import tempfile
    ap = argparse.ArgumentParser(description='2 kHz input flood into the twin node')
    ap.add_argument('--seconds', type=float, default=60.0)
    ap.add_argument('--rate', type=float, default=RATE_HZ)
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        result = flood(a.seconds, d, a.rate)
    print(json.dumps(result, indent=2))
    check(result)
