"""Checkpoints (isph_twin.twin.checkpoint): N steps equal N/2 steps + save + load + N/2 steps, bit
for bit (also in a fresh process); writes stay inside the checkpoint folder and are atomic; bad
files are refused with CheckpointError and leave the twin as it was; periodic saves keep the
newest K files."""

import json
import os
import subprocess
import sys
import zipfile

import numpy as np
import pytest

from isph_twin import params
from isph_twin.core.solver import State
from isph_twin.twin import checkpoint
from isph_twin.twin.checkpoint import CheckpointError
from isph_twin.twin.twin import Twin

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _cfg(name):
    return params.load_config(os.path.join(ROOT, 'config', f'{name}_twin.yaml'))


def _steps(tw, n):
    for _ in range(n):
        tw.step()
    return tw


def _same(a, b):
    """Field names whose arrays differ (shape, dtype or any bit), plus time and counters."""
    sa, sb = a.case.state, b.case.state
    diff = [f for f in State.FIELDS if not np.array_equal(getattr(sa, f), getattr(sb, f))]
    if (sa.t, sa.step, a.steps, a.idle_steps) != (sb.t, sb.step, b.steps, b.idle_steps):
        diff.append('t/step')
    if not np.array_equal(a.case.bed.pick, b.case.bed.pick) or a.scour() != b.scour() or \
            not np.array_equal(a.case.bed.exit_gradient, b.case.bed.exit_gradient) or \
            a.case.bed.counts != b.case.bed.counts or _scalars(a.case.bed) != _scalars(b.case.bed):
        diff.append('bed')
    if _scalars(a.case) != _scalars(b.case) or _scalars(a.case.inlet) != _scalars(b.case.inlet):
        diff.append('case/inlet')
    return diff


def _scalars(obj):
    return {k: v for k, v in vars(obj).items() if isinstance(v, (bool, int, float, str))}


N = {'vertical_jet': 16, 'seawall_overflow': 24}


@pytest.fixture(scope='module')
def runs(tmp_path_factory):
    """Per case: (configuration, twin after N steps, checkpoint after N/2 steps)."""
    out = {}
    for name, n in N.items():
        cfg = _cfg(name)
        half = _steps(Twin(cfg), n // 2)
        folder = tmp_path_factory.mktemp(name)
        out[name] = (cfg, _steps(Twin(cfg), n), checkpoint.save(half, 'half.npz', folder), half)
    return out


@pytest.mark.parametrize('name', sorted(N))
def test_resume_repeats_the_uninterrupted_run_bit_for_bit(runs, name):
    cfg, whole, path, half = runs[name]
    meta = checkpoint.read_metadata(path)
    assert meta['exact_resume'] and meta['step'] == half.case.state.step
    assert meta['config'] == half.cfg and meta['t'] == half.t
    resumed = checkpoint.load(path)
    assert resumed is not half and _same(resumed, half) == []
    _steps(resumed, N[name] - N[name] // 2)
    assert _same(resumed, whole) == []
    assert resumed.sand_balance() == whole.sand_balance()
    assert resumed.drive_value() == whole.drive_value()


def test_resume_in_a_fresh_process(runs, tmp_path):
    """The same across processes: nothing but the file carries the state."""
    cfg, whole, path, _ = runs['seawall_overflow']
    n = N['seawall_overflow'] - N['seawall_overflow'] // 2
    code = ('import sys; from isph_twin.twin import checkpoint\n'
            'tw = checkpoint.load(sys.argv[1])\n'
            f'for _ in range({n}): tw.step()\n'
            'checkpoint.save(tw, "b.npz", sys.argv[2])\n')
    proc = subprocess.run([sys.executable, '-c', code, path, str(tmp_path)],
                          capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    other = checkpoint.load(tmp_path / 'b.npz')
    assert _same(other, whole) == []


def test_without_the_stored_hierarchy_the_resume_stays_close(runs, tmp_path):
    """Drop the multigrid hierarchy from a checkpoint (what solver.amg other than rs_numba
    gives): the first step rebuilds it and re-sorts the particles by cell. That is exact when
    the uninterrupted run rebuilt there too (here: the crest inlet had just added particles),
    otherwise the round-off changes (measured: 3e-9 m in positions 20 steps after a cut in
    the middle of a rebuild cycle). Bound: 1e-6 m, pressures 1e-3 of rho0 g dx."""
    cfg, whole, src, _ = runs['seawall_overflow']
    with np.load(src) as z:
        arrays = {k: z[k] for k in z.files if not k.startswith('ppe.')}
    meta = json.loads(arrays.pop('meta').tobytes())
    meta['ppe']['hierarchy'] = None
    dst = checkpoint.write_atomic(str(tmp_path / 'noh.npz'), meta, arrays)
    tw = checkpoint.load(dst)
    _steps(tw, N['seawall_overflow'] - N['seawall_overflow'] // 2)
    a, b = tw.case.state, whole.case.state
    ia, ib = np.argsort(a.ids), np.argsort(b.ids)        # the rebuild re-sorted them
    assert np.array_equal(a.ids[ia], b.ids[ib])
    assert np.abs(a.pos[ia] - b.pos[ib]).max() < 1e-6
    assert np.abs(a.p[ia] - b.p[ib]).max() < 1e-3 * 1000.0 * 9.81 * 0.3


def test_paths_stay_inside_the_checkpoint_folder(tmp_path):
    base = tmp_path / 'ck'
    base.mkdir()
    os.symlink(tmp_path, base / 'up')
    os.symlink(tmp_path / 'elsewhere.npz', base / 'dangling.npz')
    tw = Twin(_cfg('seawall_overflow'))
    for bad in ('../x.npz', 'a/../../x.npz', str(tmp_path / 'x.npz'), 'up/x.npz',
                'dangling.npz', 'x.txt', '', '..'):
        with pytest.raises(CheckpointError):
            checkpoint.save(tw, bad, base)
    with pytest.raises(CheckpointError, match='no checkpoint folder'):
        checkpoint.save(tw, 'x.npz', '')
    ok = checkpoint.save(tw, 'x.npz', base)
    assert ok == os.path.join(os.path.realpath(base), 'x.npz')
    assert sorted(os.listdir(tmp_path)) == ['ck']
    assert sorted(os.listdir(base)) == ['dangling.npz', 'up', 'x.npz']


def test_a_failed_write_leaves_the_previous_checkpoint(tmp_path, monkeypatch):
    tw = _steps(Twin(_cfg('vertical_jet')), 3)
    path = checkpoint.save(tw, 'c.npz', tmp_path)
    before = open(path, 'rb').read()
    _steps(tw, 2)

    def broken(f, **arrays):
        f.write(b'PK\x03\x04 half a zip')
        raise OSError(28, 'No space left on device')

    monkeypatch.setattr(checkpoint.np, 'savez', broken)
    with pytest.raises(CheckpointError, match='No space left'):
        checkpoint.save(tw, 'c.npz', tmp_path)
    monkeypatch.undo()
    assert open(path, 'rb').read() == before
    assert os.listdir(tmp_path) == ['c.npz']                  # no temporary file left
    assert checkpoint.read_metadata(path)['twin']['steps'] == 3
    assert checkpoint.load(path).steps == 3


def test_bad_files_are_refused_and_leave_the_twin_unchanged(runs, tmp_path):
    jet = Twin(_cfg('vertical_jet'))
    _, _, good, sea = runs['seawall_overflow']
    before = sea.snapshot()
    (tmp_path / 'text.npz').write_text('not a zip')
    with zipfile.ZipFile(tmp_path / 'nometa.npz', 'w') as z:
        z.writestr('x.npy', b'')
    with np.load(good) as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(arrays.pop('meta').tobytes())
    checkpoint.write_atomic(str(tmp_path / 'v2.npz'), dict(meta, version=2), arrays)
    short = dict(arrays, **{'state.vel': arrays['state.vel'][:-1]})
    checkpoint.write_atomic(str(tmp_path / 'short.npz'), meta, short)
    nan = dict(arrays, **{'state.p': np.full_like(arrays['state.p'], np.nan)})
    checkpoint.write_atomic(str(tmp_path / 'nan.npz'), meta, nan)
    # one flipped bit in an array's npy header (its byte order): np.load alone reads that
    # array without reaching the end of the member, where zipfile would check the CRC
    raw = bytearray(open(good, 'rb').read())
    at = raw.index(b"'descr': '<f8'", raw.index(b'state.normal.npy')) + len("'descr': '")
    raw[at] ^= ord('<') ^ ord('>')
    (tmp_path / 'header.npz').write_bytes(bytes(raw))
    cases = {'text.npz': 'not a readable checkpoint', 'nometa.npz': 'not an isph_twin',
             'v2.npz': 'version 2', 'short.npz': 'state.vel has shape',
             'nan.npz': 'not finite', 'missing.npz': 'cannot read',
             'header.npz': 'state.normal.npy fails its CRC'}
    for name, why in cases.items():
        with pytest.raises(CheckpointError, match=why) as e:
            checkpoint.restore_into(sea, tmp_path / name)
        assert name in str(e.value)
    with pytest.raises(CheckpointError, match='another model configuration'):
        checkpoint.restore_into(jet, good)
    after = sea.snapshot()              # the state protocol's tree (Twin.state_dict)
    assert (after['steps'], after['idle_steps']) == (before['steps'], before['idle_steps'])
    assert after['case']['scalars'] == before['case']['scalars']
    for f in State.FIELDS:
        assert np.array_equal(after['case']['model']['state'][f],
                              before['case']['model']['state'][f])
    assert np.array_equal(after['case']['bed']['pick'], before['case']['bed']['pick'])
    assert np.array_equal(after['case']['bed']['exit_gradient'],
                          before['case']['bed']['exit_gradient'])
    with pytest.raises(CheckpointError, match='model keys cannot be overridden'):
        checkpoint.load(good, overrides={'solver.dx': 0.1})
    tw = checkpoint.load(good, overrides={'node.pacing': 'free'})
    assert tw.cfg['node.pacing'] == 'free' and _same(tw, sea) == []


def test_periodic_checkpoints_keep_the_newest(tmp_path):
    now = [0.0]
    tw = Twin(_cfg('vertical_jet'))

    class Sup:
        state = 'OK'

    sup = Sup()
    ck = checkpoint.Checkpointer(tw, tmp_path / 'ck', every_s=10.0, keep=2,
                                 clock=lambda: now[0], supervisor=sup)
    saved = []
    for k in range(12):
        tw.step()
        now[0] += 3.0
        sup.state = 'RECOVERING' if k == 3 else 'OK'
        p = ck.maybe_save()
        if p:
            saved.append((k, os.path.basename(p)))
    # due at 12 s (k = 3) but the supervisor was recovering: saved at the next call
    assert saved == [(4, 'checkpoint_000000.npz'), (8, 'checkpoint_000001.npz')]
    ck.save()                                                   # shutdown
    assert [os.path.basename(p) for p in ck.files()] == ['checkpoint_000001.npz',
                                                         'checkpoint_000002.npz']
    assert checkpoint.latest(tmp_path / 'ck') == ck.last_path
    assert checkpoint.load(ck.last_path).steps == 12
    ck2 = checkpoint.Checkpointer(tw, tmp_path / 'ck', every_s=0.0, keep=2)
    assert ck2.maybe_save() is None                             # every_s = 0: only save()
    assert os.path.basename(ck2.save()) == 'checkpoint_000003.npz'
    with pytest.raises(CheckpointError):
        checkpoint.Checkpointer(tw, tmp_path, prefix='../x')


@pytest.mark.parametrize('name', sorted(N))
def test_state_protocol_in_memory_repeats_the_run_bit_for_bit(runs, name):
    """The checkpoint is the state protocol's tree on disk; the tree itself, deep-copied from
    the half-way twin (Twin.state_dict with the PPE hierarchy) into a fresh twin, continues
    bit for bit as the uninterrupted run; without the hierarchy (a snapshot) the fresh twin
    sets one up and stays finite."""
    import copy
    cfg, whole, path, half = runs[name]
    tree = copy.deepcopy(half.state_dict(with_ppe=True))
    fresh = Twin(cfg)
    fresh.load_state_dict(tree)
    assert _same(fresh, half) == []
    _steps(fresh, N[name] - N[name] // 2)
    assert _same(fresh, whole) == []
    snap = Twin(cfg)
    snap.restore(half.snapshot())
    assert _same(snap, half) == [] and snap.case.model.ppe.needs_rebuild
    _steps(snap, 2)
    assert np.isfinite(snap.case.state.vel).all()
    other = Twin(_cfg('vertical_jet' if name == 'seawall_overflow' else 'seawall_overflow'))
    with pytest.raises(ValueError, match='inlet does not fit'):
        other.load_state_dict(tree)
