#!/usr/bin/env python3
"""The main job through the ROS 2 node (issue 5, section 5): ``make main-job``.

1. starts ``isph-twin node`` on localhost (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST,
   ROS_DOMAIN_ID 61) with the seawall twin (config/seawall_overflow_twin.yaml), the node's
   default realtime pacing (``--pacing realtime``: the model follows the input clock, the
   newest stamp plus the time since it arrived, with the level held after the newest sample,
   as a live twin must; ``--pacing input``: never past the newest stamp, so the forcing is
   the offline run's interpolation but the lag grows to the 5-s sample spacing), recording
   its inputs and outputs as MCAP (OUT/mcap), a Rerun recording (OUT/run.rrd) and a
   checkpoint at shutdown (OUT/checkpoints);
2. replays ``/water_level`` of bags/kamaishi_2011 into it with ``isph-twin replay`` from
   --start (default 1465 s after the bag's first sample: the sea reaches the 6 m crest at
   1469 s) for --duration seconds of bag time (default 20; the samples are 5 s apart, the one
   at the end of the window is included) at --rate (default 1, real time), --settle seconds
   after the replay sees the node's subscription;
3. waits until the model has caught up with the last sample (lag under one time step), stops
   the node with SIGTERM (it closes the MCAP and the .rrd and writes its checkpoint) and writes
   OUT/summary.json: maximum scour depth, real-time factor, lag behind the newest stamp and
   behind the input clock, input and output counts, wall times, file sizes.

Run from the repository root (what ``make main-job`` does):

    .venv/bin/python scripts/main_job.py [--out out/main_job] [--start 1465] [--duration 30]
"""

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(ROOT, 'test'))

DOMAIN = 61
BAG = os.path.join(ROOT, 'bags', 'kamaishi_2011')
CONFIG = os.path.join(ROOT, 'config', 'seawall_overflow_twin.yaml')


def _env():
    env = os.environ.copy()
    env.update({'ROS_DOMAIN_ID': str(DOMAIN), 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST',
                'ROS_LOG_DIR': env.get('ROS_LOG_DIR', os.path.join(ROOT, '.ros_log')),
                'NUMBA_CACHE_DIR': env.get('NUMBA_CACHE_DIR', os.path.join(ROOT,
                                                                           '.numba_cache')),
                'NUMBA_THREADING_LAYER': 'omp', 'PYTHONUNBUFFERED': '1', 'CI': '1'})
    env.pop('ROS_LOCALHOST_ONLY', None)
    return env


def _num(v):
    try:
        return float(v)
    except (TypeError, ValueError):
        return None


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--out', default=os.path.join(ROOT, 'out', 'main_job'))
    ap.add_argument('--start', type=float, default=1465.0, help='bag time [s] of model t = 0')
    ap.add_argument('--duration', type=float, default=20.0, help='bag time to replay [s]')
    ap.add_argument('--rate', type=float, default=1.0, help='replay rate')
    ap.add_argument('--timeout', type=float, default=1800.0, help='give up after [s]')
    ap.add_argument('--settle', type=float, default=2.0,
                    help='seconds the replay waits after it sees the subscriber, before the '
                    'first sample (discovery completes both ways; without it the first '
                    'sample reached the node about 1 s late, a lag that the input clock kept '
                    'until the second sample)')
    ap.add_argument('--pacing', choices=('realtime', 'input'), default='realtime',
                    help='node.pacing: realtime (the model follows the input clock, the '
                    'level held after the newest sample) or input (never past the newest '
                    'stamp: the forcing interpolated as offline, lag up to the sample '
                    'spacing)')
    a = ap.parse_args(argv)
    os.environ.update(_env())        # this process's client joins the same domain
    import node_client as nc
    from isph_twin.io import bagio
    from isph_twin.io import ros_conv

    out = os.path.abspath(a.out)
    os.makedirs(out, exist_ok=True)
    for sub in ('mcap', 'checkpoints'):          # this job's own folders: start afresh
        if os.path.isdir(os.path.join(out, sub)):
            shutil.rmtree(os.path.join(out, sub))
    t_job = time.monotonic()
    client = nc.Client(DOMAIN, name='main_job_client')
    node = nc.NodeProcess(['--config', CONFIG, '--mcap', os.path.join(out, 'mcap'),
                           '--rerun', os.path.join(out, 'run.rrd'),
                           '--checkpoint-dir', os.path.join(out, 'checkpoints'),
                           '--ros-args', '-p', f'node.pacing:={a.pacing}',
                           '-p', 'node.lag_warn:=1000.0', '-p', 'node.input_timeout:=0.0',
                           '-p', 'checkpoint.every:=0.0'],
                          DOMAIN, os.path.join(out, 'node.log'))
    replay = None
    diags = []          # (arrival monotonic, level, values)
    seen = [0]

    def collect():
        with client._lock:
            new = client.msgs['/diagnostics'][seen[0]:]
            seen[0] += len(new)
        for t, arr in new:
            for st in arr.status:
                if st.name == 'isph_twin: twin':
                    diags.append((t, ros_conv.level_name(st.level), ros_conv.status_values(st)))
    try:
        client.spin_until(lambda: collect() or bool(diags), 300, what='node diagnostics',
                          proc=node)
        t_node_ready = time.monotonic()
        replay_log = open(os.path.join(out, 'replay.log'), 'w', encoding='utf-8')
        # the last sample of the window (5-s spacing) is included
        replay = subprocess.Popen(
            [sys.executable, '-m', 'isph_twin.cli', 'replay', BAG, '--start', repr(a.start),
             '--duration', repr(a.duration + 1e-3), '--rate', repr(a.rate), '--topics',
             '/water_level', '--wait-subscribers', '30', '--delay', repr(a.settle)],
            cwd=ROOT, env=_env(), stdout=replay_log, stderr=subprocess.STDOUT)
        t_replay = time.monotonic()

        def caught_up():
            collect()
            if replay.poll() is None or not diags:
                return False
            v = diags[-1][2]
            lag = _num(v.get('lag'))
            return (v.get('state') in ('running', 'error') and lag is not None
                    and diags[-1][0] > t_replay_end[0] and lag <= 0.05)
        t_replay_end = [float('inf')]

        def tick():
            if replay.poll() is not None and t_replay_end[0] == float('inf'):
                t_replay_end[0] = time.monotonic()
        client.spin_until(caught_up, a.timeout, tick=tick, what='model caught up', proc=node)
        t_done = time.monotonic()
        replay_code = replay.returncode
    finally:
        code = node.stop(timeout=60, sig=signal.SIGTERM)
        if replay is not None and replay.poll() is None:
            replay.send_signal(signal.SIGINT)
            replay.wait(20)
        client.close()
    t_end = time.monotonic()

    running = [d for d in diags if d[2].get('state') == 'running']
    last = diags[-1][2]
    sim_t = _num(last['sim_time'])
    t_first = running[0][0] if running else t_replay
    lags = [_num(d[2].get('lag')) for d in running if _num(d[2].get('lag')) is not None]
    clock_lags = [_num(d[2].get('lag_clock')) for d in running
                  if _num(d[2].get('lag_clock')) is not None]
    problems = []
    with bagio.open_bag(os.path.join(out, 'mcap'), warn=problems.append) as bag:
        topics = {n: t.count for n, t in bag.topics.items()}
        n_listed = bag.info.get('message_count') if bag.info else None
        depth_max, x_max = 0.0, None
        for m in bag.messages(topics=['/scour_depth_stamped']):
            if m.msg.point.z >= depth_max:
                depth_max, x_max = float(m.msg.point.z), float(m.msg.point.x)
        bag_bytes = sum(os.path.getsize(f) for f in bag.files)
    rrd = os.path.join(out, 'run.rrd')
    summary = {
        'job': 'seawall_overflow twin node driven by bags/kamaishi_2011 over DDS',
        'config': os.path.relpath(CONFIG, ROOT),
        'bag': os.path.relpath(BAG, ROOT),
        'window': {'bag_start_s': a.start, 'duration_s': a.duration, 'replay_rate': a.rate},
        'ros_domain_id': DOMAIN, 'discovery': 'LOCALHOST', 'pacing': a.pacing,
        'status': last.get('state'), 'node_exit_code': code, 'replay_exit_code': replay_code,
        'simulated_time_s': sim_t,
        'max_scour_depth_m': _num(last.get('max_scour_depth')),
        'max_scour_depth_seen_m': depth_max, 'x_at_max_depth_m': x_max,
        'wall_time_s': {'job': round(t_end - t_job, 1),
                        'node_start': round(t_node_ready - t_job, 1),
                        'replay': round(t_replay_end[0] - t_replay, 1),
                        'first_input_to_caught_up': round(t_done - t_first, 1),
                        'shutdown': round(t_end - t_done, 1)},
        'real_time_factor': round(sim_t / (t_done - t_first), 4) if sim_t else None,
        # behind the newest stamp (what input pacing bounds) and behind the input clock (the
        # newest stamp plus the time since it arrived: what realtime pacing follows)
        'lag_s': {'max': max(lags) if lags else None, 'final': _num(last.get('lag'))},
        'lag_clock_s': {'max': max(clock_lags) if clock_lags else None,
                        'median': (sorted(clock_lags)[len(clock_lags) // 2]
                                   if clock_lags else None),
                        'final': _num(last.get('lag_clock'))},
        'inputs': {'accepted': int(last['accepted_inputs']),
                   'rejected': int(last['rejected_inputs']),
                   'dropped': int(last['dropped_inputs']),
                   'recorded': topics.get('/water_level', 0)},
        'steps': int(last['steps']), 'idle_steps': int(last['idle_steps']),
        'particles': int(last['particles']),
        'supervisor': {k[len('supervisor.'):]: last[k] for k in
                       ('supervisor.state', 'supervisor.faults', 'supervisor.rollbacks',
                        'supervisor.errors', 'supervisor.last_fault') if k in last},
        'model_warnings': int(last['model_warnings']),
        'diagnostics_received': len(diags),
        'mcap': {'dir': os.path.join(out, 'mcap'), 'bytes': bag_bytes,
                 'messages': sum(topics.values()), 'listed_in_metadata': n_listed,
                 'topics': topics, 'read_problems': problems},
        'rerun': {'file': rrd, 'bytes': os.path.getsize(rrd) if os.path.isfile(rrd) else 0},
        'checkpoints': sorted(os.listdir(os.path.join(out, 'checkpoints')))
        if os.path.isdir(os.path.join(out, 'checkpoints')) else [],
    }
    with open(os.path.join(out, 'summary.json'), 'w', encoding='utf-8') as f:
        json.dump(summary, f, indent=2)
        f.write('\n')
    print(json.dumps(summary, indent=2))
    ok = code == 0 and replay_code == 0 and not problems and summary['status'] == 'running'
    return 0 if ok else 1


if __name__ == '__main__':
    sys.exit(main())
