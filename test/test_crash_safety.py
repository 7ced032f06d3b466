"""Crash safety of the recordings: a recorder killed with SIGKILL in the middle of a run leaves
an MCAP bag that reads back (isph_twin.io.bagio and mcap's own sequential reader) up to its last
complete chunk, and isph_twin.io.recover turns it into a complete bag; a recorder stopped by
SIGTERM or SIGINT (isph_twin.io.shutdown.GracefulExit) closes the MCAP bag (summary, footer,
final metadata.yaml) and the Rerun recording (footer) properly.

The recorders run in child processes of this venv (rclpy, mcap and rerun, no numba), killed by
the test once they have written a few chunks."""

import os
import select
import signal
import subprocess
import sys
import time
import warnings

import pytest
import yaml

from isph_twin.io import bagio
from isph_twin.io import record
from isph_twin.io import recover
from isph_twin.io.shutdown import GracefulExit

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONFIG = {'case': 'seawall_overflow', 'solver.dx': 0.3, 'seawall.crest_height': 6.0}

CHILD = r"""
import os, sys, time
from geometry_msgs.msg import PointStamped
from isph_twin.io import record
from isph_twin.io import rerun_view
from isph_twin.io.shutdown import GracefulExit

out, mode = sys.argv[1], sys.argv[2]
config = {'case': 'seawall_overflow', 'solver.dx': 0.3, 'seawall.crest_height': 6.0}


def level(i):
    m = PointStamped()
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(i * 10**7, 10**9)
    m.header.frame_id = 'isph_twin'
    m.point.z = float(i)
    return m


with GracefulExit() as g:
    rec = g.add(record.Recorder(out, 'run', compression='zstd', chunk_size=2048,
                                config=config))
    lg = g.add(rerun_view.RerunLogger(path=os.path.join(out, 'run.rrd'), fps=0.0))
    t0 = time.monotonic()
    while not lg.ready and time.monotonic() - t0 < 30:
        time.sleep(0.01)
    print('started', flush=True)
    i, pos = 0, rec.files[-1].pos
    while not g.requested:
        rec.write('water_level', level(i), i * 10**7)
        lg.log_scalars(i * 0.01, i, {'water_level': float(i)})
        i += 1
        if rec.files[-1].pos != pos:            # a chunk went to the file
            pos = rec.files[-1].pos
            print('flushed', i, flush=True)
        time.sleep(0.0005)
print('closed', i, flush=True)
sys.exit(g.exit_code)
"""


def _child(tmp_path):
    env = dict(os.environ, CI='1', PYTHONUNBUFFERED='1')
    return subprocess.Popen([sys.executable, '-c', CHILD, str(tmp_path), 'run'], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)


def _lines_until(proc, want, timeout=60.0):
    """Read the child's lines until ``want(lines)``; the lines so far."""
    lines, deadline = [], time.monotonic() + timeout
    while not want(lines):
        left = deadline - time.monotonic()
        if left <= 0 or proc.poll() is not None:
            proc.kill()
            raise AssertionError(f'child gave {lines[-3:]}; stderr: {proc.stderr.read()}')
        ready, _, _ = select.select([proc.stdout], [], [], left)
        if ready:
            line = proc.stdout.readline()
            if line:
                lines.append(line.split())
    return lines


def _flushes(lines):
    return [int(w[1]) for w in lines if w and w[0] == 'flushed']


def _levels(path, warn):
    with bagio.open_bag(path, warn=warn) as b:
        return [m.msg.point.z for m in b.messages()]


def _stream_count(path):
    """Messages that mcap's own sequential reader gets before the file ends."""
    from mcap.records import Message
    from mcap.stream_reader import StreamReader
    n = 0
    with open(path, 'rb') as f:
        try:
            for r in StreamReader(f, validate_crcs=True).records:
                n += isinstance(r, Message)
        except Exception:           # EndOfFile / a record cut off: where the crash struck
            pass
    return n


def test_sigkill_leaves_a_bag_readable_to_its_last_complete_chunk_and_recover_mends_it(
        tmp_path):
    from mcap.reader import make_reader
    from rosbags.rosbag2 import Reader
    from isph_twin.io.rerun_view import read_recording
    proc = _child(tmp_path)
    _lines_until(proc, lambda ls: ['started'] in ls)
    t_start = time.monotonic()
    lines = _lines_until(proc, lambda ls: len(_flushes(ls)) >= 4
                         and time.monotonic() - t_start > 1.0)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    lines += [ln.split() for ln in proc.stdout.read().splitlines()]
    assert proc.returncode == -signal.SIGKILL
    flushed = max(_flushes(lines))
    bag = str(tmp_path / 'run')
    mcap = os.path.join(bag, 'run_0.mcap')
    problems = []
    zs = _levels(bag, problems.append)
    k = len(zs)
    assert zs == [float(i) for i in range(k)]                 # a prefix, in order, no gap
    assert k >= flushed                                       # every chunk flushed is there
    assert any(mcap in p and 'byte' in p for p in problems), problems
    assert _stream_count(mcap) == k                           # the mcap library agrees
    with open(mcap, 'rb') as f:
        assert f.read()[-8:] != bagio.MAGIC                   # no footer: cut short
    # the Rerun recording of the killed process: no footer, but readable as a stream
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter('always')
        from rerun.chunk import RrdReader
        RrdReader(str(tmp_path / 'run.rrd'))
    assert any('no footer' in str(x.message) for x in w)
    rows = read_recording(tmp_path / 'run.rrd')['/series/water_level']
    vals = [v for v in rows['components']['Scalars:scalars']]
    assert 0 < len(vals) and vals == [float(i) for i in range(len(vals))]

    rep = recover.recover(bag, tmp_path, 'mended')
    assert rep['messages'] == k and rep['topics'] == {'/water_level': k}
    assert rep['listed_messages'] == 0                       # the stale metadata.yaml
    assert rep['problems'] and not rep['skipped_topics']
    fixed = str(tmp_path / 'mended')
    again = []
    assert _levels(fixed, again.append) == zs and again == []
    with bagio.open_bag(fixed) as b:
        assert all(f.has_summary for f in b._files)
        assert bagio.read_config(fixed) == bagio.read_config(bag) == CONFIG
        assert b.metadata[recover.RECOVERED_METADATA]['messages'] == str(k)
        with bagio.open_bag(bag, warn=lambda t: None) as src:
            assert b.topics['/water_level'].qos == src.topics['/water_level'].qos
    with open(os.path.join(fixed, 'mended_0.mcap'), 'rb') as f:
        summary = make_reader(f).get_summary()
        assert summary.statistics.message_count == k
    with Reader(fixed) as r:                                  # rosbags: metadata.yaml v9
        assert r.message_count == k
    with open(os.path.join(fixed, 'metadata.yaml'), encoding='utf-8') as f:
        info = yaml.safe_load(f)['rosbag2_bagfile_information']
    assert info['message_count'] == k and info['relative_file_paths'] == ['mended_0.mcap']
    with pytest.raises(record.RecordError, match='already holds a bag'):
        recover.recover(bag, tmp_path, 'mended')
    with pytest.raises(record.RecordError, match='folder of the source bag'):
        recover.recover(bag, tmp_path, 'run', overwrite=True)
    assert recover.main([str(tmp_path / 'nothing'), str(tmp_path)]) == 2


@pytest.mark.parametrize('sig', [signal.SIGTERM, signal.SIGINT])
def test_sigterm_and_sigint_close_mcap_and_rerun_files(tmp_path, sig):
    from mcap.reader import make_reader
    from rerun.chunk import RrdReader
    proc = _child(tmp_path)
    _lines_until(proc, lambda ls: len(_flushes(ls)) >= 2)
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + sig, err
    n = int([ln.split() for ln in out.splitlines() if ln.startswith('closed')][0][1])
    bag = str(tmp_path / 'run')
    problems = []
    assert _levels(bag, problems.append) == [float(i) for i in range(n)]
    assert problems == []
    with open(os.path.join(bag, 'run_0.mcap'), 'rb') as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics.message_count == n
    with open(os.path.join(bag, 'metadata.yaml'), encoding='utf-8') as f:
        assert yaml.safe_load(f)['rosbag2_bagfile_information']['message_count'] == n
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter('always')
        reader = RrdReader(str(tmp_path / 'run.rrd'))
        reader.store()                      # needs the footer (manifest)
    assert not [x for x in w if 'footer' in str(x.message)]


def test_graceful_exit_as_the_runs_stop():
    """The one signal helper: the first signal is told and returned by stop(), the second
    raises (KeyboardInterrupt for ``isph-twin run``, SystemExit by default); closers run once
    and the old handlers come back."""
    old = signal.getsignal(signal.SIGTERM)
    told, closed = [], []
    with pytest.raises(KeyboardInterrupt):
        with GracefulExit(echo=told.append, interrupt=True) as stop:
            stop.add(lambda: closed.append(1))
            assert stop() is None
            os.kill(os.getpid(), signal.SIGTERM)
            assert stop() == 'SIGTERM' and stop.requested and stop.exit_code == 128 + 15
            assert len(told) == 1 and 'SIGTERM: stopping after the current step' in told[0]
            os.kill(os.getpid(), signal.SIGTERM)
    assert closed == [1] and signal.getsignal(signal.SIGTERM) is old
    with pytest.raises(SystemExit) as e:
        with GracefulExit():
            os.kill(os.getpid(), signal.SIGINT)
            os.kill(os.getpid(), signal.SIGINT)
    assert e.value.code == 128 + 2
