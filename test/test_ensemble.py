"""Storm ensembles on Dask (isph_twin.ensemble, ``isph-twin ensemble``): the spec is validated
against the parameter declarations; the quick ensemble (config/ensemble_quick.yaml, 4 members
of 3 s) completes on a 2-worker LocalCluster with one worker killed mid-member, and on a
scheduler and two workers started as separate processes with Dask's own ``dask scheduler`` /
``dask worker`` commands (through the command line), with the same numbers; a resumed ensemble
runs only the members without a summary; a member that cannot be built is recorded and the
others go on; ensemble.json equals the statistics computed here from the members' own files."""

import glob
import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
import yaml

from isph_twin import cli
from isph_twin import params
from isph_twin.ensemble import spec as ens_spec
from isph_twin.ensemble.spec import SpecError

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONFIG = os.path.join(ROOT, 'config')
QUICK = os.path.join(CONFIG, 'ensemble_quick.yaml')
SPECS = sorted(glob.glob(os.path.join(CONFIG, 'ensemble_*.yaml')))


def _quick_doc(**changes):
    with open(QUICK, encoding='utf-8') as f:
        doc = yaml.safe_load(f)
    doc.update(changes)
    return doc


def _env():
    env = os.environ.copy()
    env['PYTHONPATH'] = ROOT + (os.pathsep + env['PYTHONPATH'] if env.get('PYTHONPATH') else '')
    env.update(NUMBA_NUM_THREADS='1', OMP_NUM_THREADS='1', OPENBLAS_NUM_THREADS='1')
    return env


def _summaries(out):
    docs = {}
    for path in sorted(glob.glob(os.path.join(out, '*', 'summary.json'))):
        with open(path, encoding='utf-8') as f:
            docs[os.path.basename(os.path.dirname(path))] = json.load(f)
    return docs


def _json(path):
    with open(path, encoding='utf-8') as f:
        return json.load(f)


# ------------------------------------------------------------------------------ the spec
@pytest.mark.parametrize('path', SPECS, ids=os.path.basename)
def test_shipped_specs_load(path):
    spec = ens_spec.load_spec(path)
    assert spec['case'] == 'seawall_overflow' and spec['storms']
    assert all(os.path.exists(s['bag']) for s in spec['storms'])


def test_quick_spec_plans_four_members():
    spec = ens_spec.load_spec(QUICK)
    ms = ens_spec.members(spec)
    assert [m['name'] for m in ms] == [f'kamaishi-{k:03d}' for k in range(4)]
    assert sorted((m['bag_start'], m['set']['forcing.factor']) for m in ms) == [
        (1469.0, 1.0), (1469.0, 1.5), (1469.02, 1.0), (1469.02, 1.5)]
    assert all(m['duration'] == 3.0 and m['set']['output_interval'] == 0.5 for m in ms)


@pytest.mark.parametrize('change, match', [
    ({'grid': {'sand.d': [0.001]}}, r'grid\.sand\.d: unknown parameter'),
    ({'grid': {'sand.porosity': [0.4, 1.5]}}, r'grid\.sand\.porosity\[1\]: sand\.porosity'),
    ({'grid': {'forcing.factor': [1.0, 2.0]}},
     r'grid\.forcing\.factor: 2 is outside the uncertainty .*factors 0\.7 to 1\.5'),
    ({'set': {'forcing': {'factor': 0.5}}, 'grid': {'bag_start_shift': [0.0]}},
     r'set\.forcing\.factor: 0\.5 is outside'),
    ({'grid': {'duration': [1.0]}}, r'grid\.duration: duration is set by the ensemble'),
    ({'grid': {'bag_start_shift': [-2000.0]}}, r'before its first sample'),
    ({'set': {'solver': {'dxx': 0.1}}}, r'set\.solver\.dxx: unknown parameter'),
    ({'storms': [{'name': 'k', 'bag': 'nope', 'start': 0.0, 'duration': 1.0}]},
     r'storms\[0\]\.bag: .*nope does not exist'),
    ({'storms': [{'name': 'k', 'bag': '../bags/kamaishi_2011', 'start': 0.0}]},
     r"storms\[0\]: missing 'duration'"),
    ({'latin_hypercube': {'size': 4, 'seed': 1, 'ranges': {'sand.porosity': [0.5, 0.3]}}},
     r'latin_hypercube: give one sampling'),
    ({'case': 'dam_break'}, r'case: .*takes no input'),
    ({'members': 3}, r'members: unknown key'),
])
def test_a_bad_spec_names_the_entry(change, match):
    with pytest.raises(SpecError, match=match):
        ens_spec.normalize(_quick_doc(**change), CONFIG)


def test_latin_hypercube_is_seeded_stratified_and_in_range():
    ranges = {'sand.grain_diameter': [0.5e-3, 2.0e-3], 'sand.porosity': [0.35, 0.45],
              'sand.grain_density': [1600.0, 2650.0], 'bag_start_shift': [-0.02, 0.02]}
    doc = _quick_doc(latin_hypercube={'size': 8, 'seed': 3, 'ranges': ranges})
    del doc['grid']
    a = ens_spec.normalize(doc, CONFIG)['samples']
    assert a == ens_spec.normalize(doc, CONFIG)['samples']         # reproducible
    doc['latin_hypercube']['seed'] = 4
    assert a != ens_spec.normalize(doc, CONFIG)['samples']
    for name, (lo, hi) in ranges.items():
        v = np.array([s[name] for s in a])
        assert np.all((v >= lo) & (v <= hi))
        bins = np.floor((v - lo) / (hi - lo) * 8).astype(int)
        assert sorted(bins) == list(range(8)), name                # one sample per stratum


def test_cli_reports_a_bad_spec_with_exit_code_2(tmp_path, capsys):
    bad = tmp_path / 'bad.yaml'
    storm = {'name': 'k', 'bag': os.path.join(ROOT, 'bags', 'kamaishi_2011'),
             'start': 1469.0, 'duration': 1.0}
    doc = _quick_doc(config=os.path.join(CONFIG, 'seawall_overflow_twin.yaml'), storms=[storm],
                     grid={'sand.grain_density': [900.0]})
    bad.write_text(yaml.safe_dump(doc))
    assert cli.main(['ensemble', str(bad), '--out', str(tmp_path / 'o')]) == cli.EXIT_USAGE
    err = capsys.readouterr().err
    assert 'grid.sand.grain_density[0]' in err and 'below the minimum' in err
    assert not (tmp_path / 'o').exists()


def test_other_commands_do_not_import_dask():
    code = ('import sys\nfrom isph_twin import cli\ncli.build_parser()\n'
            'assert not {"dask", "distributed"} & set(sys.modules), "dask imported"\n')
    proc = subprocess.run([sys.executable, '-c', code], env=_env(), capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr


def test_an_output_folder_of_another_spec_is_refused(tmp_path):
    from isph_twin.ensemble import engine
    engine.prepare(ens_spec.load_spec(QUICK), str(tmp_path))
    other = ens_spec.normalize(_quick_doc(grid={'forcing.factor': [0.8, 1.2]}), CONFIG)
    with pytest.raises(engine.EnsembleError, match='another ensemble'):
        engine.prepare(other, str(tmp_path))


# --------------------------------------------------------------- a local cluster, one killed
def _run_with_killer(spec, out, killer, stop, workers):
    """Run ``spec`` into ``out`` on a new LocalCluster of ``workers`` while ``killer`` runs in a
    thread (until ``stop`` is set, after the run); returns run_ensemble's result."""
    from isph_twin.ensemble import engine
    client, cluster = engine.open_client(workers=workers)
    thread = threading.Thread(target=killer, daemon=True)
    thread.start()
    try:
        return engine.run_ensemble(spec, out, client=client, progress=False,
                                   echo=lambda msg: None)
    finally:
        stop.set()
        thread.join()
        client.close()
        cluster.close()


@pytest.fixture(scope='module')
def local_run(tmp_path_factory):
    """The quick ensemble on a 2-worker LocalCluster; the worker running the first member seen
    stepping is killed (SIGKILL) while it runs."""
    spec = ens_spec.load_spec(QUICK)
    out = str(tmp_path_factory.mktemp('local'))
    killed, stop = {}, threading.Event()

    def killer():
        deadline = time.monotonic() + 240.0
        while not stop.is_set() and time.monotonic() < deadline:
            for path in sorted(glob.glob(os.path.join(out, '*', 'attempt.json'))):
                d = os.path.dirname(path)
                if (os.path.exists(os.path.join(d, 'series.csv'))
                        and not os.path.exists(os.path.join(d, 'summary.json'))):
                    pid = _json(path)['pid']
                    os.kill(pid, signal.SIGKILL)
                    killed.update(member=os.path.basename(d), pid=pid)
                    return
            time.sleep(0.05)

    res = _run_with_killer(spec, out, killer, stop, workers=2)
    return {'spec': spec, 'out': out, 'res': res, 'killed': killed}


def test_local_cluster_completes_every_member_after_a_killed_worker(local_run):
    out, res, killed = local_run['out'], local_run['res'], local_run['killed']
    assert killed, 'no member was seen running'
    assert res['ran'] == 4 and res['skipped'] == 0 and res['workers'] == 2
    docs = _summaries(out)
    assert sorted(docs) == [f'kamaishi-{k:03d}' for k in range(4)]
    assert {s['status'] for s in docs.values()} <= {'ok', 'degraded'}
    # the killed member ran again in another (restarted) worker process
    again = _json(os.path.join(out, killed['member'], 'attempt.json'))
    assert again['pid'] != killed['pid']
    assert next(r for r in res['reports'] if r['name'] == killed['member'])['pid'] == again['pid']
    assert res['ensemble']['completed'] == 4 and not glob.glob(os.path.join(out, '*',
                                                                            'failure.json'))


def test_a_member_whose_worker_is_lost_after_every_retry_is_recorded_as_lost(tmp_path):
    """The worker running kamaishi-000 is killed (SIGKILL) in every attempt. With
    distributed.scheduler.allowed-failures = 0, Dask gives up at the first lost worker (the
    task's ``retries`` are for exceptions, not for lost workers) and reports KilledWorker:
    the member is recorded as 'lost' (failure.json), the other member completes, and the
    aggregate lists the lost one as not completed."""
    import dask
    doc = _quick_doc(grid={'forcing.factor': [1.0, 1.2]})
    doc['storms'][0]['duration'] = 1.0
    spec = ens_spec.normalize(doc, CONFIG)
    out = str(tmp_path / 'lost')
    victim = os.path.join(out, 'kamaishi-000', 'attempt.json')
    killed, stop = [], threading.Event()

    def killer():
        while not stop.is_set():
            try:
                pid = _json(victim)['pid']
            except (OSError, ValueError, KeyError):
                pid = None
            if pid is not None and pid not in killed:
                try:
                    os.kill(pid, signal.SIGKILL)
                    killed.append(pid)
                except ProcessLookupError:
                    pass
            time.sleep(0.02)

    with dask.config.set({'distributed.scheduler.allowed-failures': 0}):
        res = _run_with_killer(spec, out, killer, stop, workers=2)
    assert len(killed) == 1, killed           # allowed-failures + 1 losses, then KilledWorker
    assert res['counts'] == {'ok': 1, 'lost': 1}, res['counts']
    fail = _json(os.path.join(out, 'kamaishi-000', 'failure.json'))
    assert fail['status'] == 'lost' and 'KilledWorker' in fail['message']
    assert not os.path.exists(os.path.join(out, 'kamaishi-000', 'summary.json'))
    assert os.path.exists(os.path.join(out, 'kamaishi-001', 'summary.json'))
    st = res['ensemble']['storms']['kamaishi']
    assert st['completed'] == 1 and st['not_completed']['kamaishi-000']['status'] == 'lost'


def test_each_member_ran_its_own_window_and_parameters(local_run):
    out = local_run['out']
    by_factor = {}
    for name, s in _summaries(out).items():
        m = _json(os.path.join(out, name, 'member.json'))
        cfg = params.load_config(os.path.join(out, name, 'config.yaml'))
        assert cfg['forcing.factor'] == m['perturbation']['forcing.factor']
        assert cfg['duration'] == 3.0 and cfg['solver.dx'] == 0.3
        assert s['forcing']['bag_start'] == m['bag_start'] and s['forcing']['factor'] == cfg[
            'forcing.factor']
        assert s['simulated_time'] >= 3.0
        by_factor.setdefault(cfg['forcing.factor'], []).append(s['scour']['max_depth'])
    # 50 % more water over the crest scours deeper than the nominal level, at both starts
    assert min(by_factor[1.5]) > max(by_factor[1.0])


def test_aggregate_equals_the_statistics_of_the_members(local_run, capsys):
    out = local_run['out']
    doc = _json(os.path.join(out, 'ensemble.json'))
    st = doc['storms']['kamaishi']
    docs = _summaries(out)
    depth = np.array([docs[k]['scour']['max_depth'] for k in sorted(docs)])
    o = st['outcomes']['scour.max_depth']
    assert o['n'] == 4
    for key, q in (('p10', 10), ('median', 50), ('p90', 90)):
        assert o[key] == pytest.approx(np.percentile(depth, q), abs=1e-12)
    assert (o['min'], o['max']) == (depth.min(), depth.max())
    ridge = [docs[k]['scour']['max_ridge'] for k in sorted(docs)]
    assert st['outcomes']['scour.max_ridge']['median'] == pytest.approx(np.median(ridge))
    # the band over time ends at the members' final depths; the bed envelope is theirs
    tb = st['max_depth_over_time']
    assert tb['t'][-1] == pytest.approx(3.0, abs=0.01)
    assert tb['median'][-1] == pytest.approx(np.median(depth), abs=1e-9)
    zb = np.array([np.loadtxt(os.path.join(out, k, 'profile.csv'), delimiter=',',
                              skiprows=1)[:, 2] for k in sorted(docs)])
    pb = st['final_profile']
    assert np.allclose(pb['zb']['min'], zb.min(axis=0))
    assert np.allclose(pb['zb']['p90'], np.percentile(zb, 90, axis=0))
    # rank correlation: the level factor, not the 20-ms shift, decides the depth here
    from scipy.stats import spearmanr
    factors = [_json(os.path.join(out, k, 'member.json'))['perturbation']['forcing.factor']
               for k in sorted(docs)]
    rho = {r['perturbation']: r['spearman'] for r in st['sensitivity']['scour.max_depth']}
    assert rho['forcing.factor'] == pytest.approx(spearmanr(factors, depth).statistic)
    assert st['most_influential']['scour.max_depth'] == 'forcing.factor'
    assert os.path.getsize(os.path.join(out, 'kamaishi_band.png')) > 10000
    # --aggregate rebuilds the same document from the member folders alone
    os.remove(os.path.join(out, 'ensemble.json'))
    os.remove(os.path.join(out, 'kamaishi_band.png'))
    assert cli.main(['ensemble', '--aggregate', out]) == cli.EXIT_OK
    assert 'max scour depth median' in capsys.readouterr().out
    assert _json(os.path.join(out, 'ensemble.json')) == doc
    assert os.path.exists(os.path.join(out, 'kamaishi_band.png'))


# ------------------------------------------------- a scheduler and workers of their own
@pytest.fixture(scope='module')
def remote(tmp_path_factory):
    """``dask scheduler`` and two ``dask worker`` processes (no nanny) on 127.0.0.1."""
    tmp = tmp_path_factory.mktemp('cluster')
    sched_file = str(tmp / 'scheduler.json')
    env = _env()
    log = open(tmp / 'cluster.log', 'w')
    procs = [subprocess.Popen([sys.executable, '-m', 'dask', 'scheduler', '--host',
                               '127.0.0.1', '--port', '0', '--no-dashboard',
                               '--scheduler-file', sched_file], env=env, stdout=log,
                              stderr=subprocess.STDOUT)]
    try:
        deadline = time.monotonic() + 60.0
        while not os.path.exists(sched_file) and time.monotonic() < deadline:
            time.sleep(0.1)
        address = _json(sched_file)['address']
        for i in range(2):
            procs.append(subprocess.Popen(
                [sys.executable, '-m', 'dask', 'worker', '--scheduler-file', sched_file,
                 '--host', '127.0.0.1', '--nthreads', '1', '--no-nanny', '--no-dashboard',
                 '--name', f'w{i}', '--local-directory', str(tmp / f'w{i}')],
                env=env, stdout=log, stderr=subprocess.STDOUT))
        from distributed import Client
        with Client(address, timeout='60s') as c:
            c.wait_for_workers(2, timeout=90)
        yield {'address': address, 'worker_pids': {p.pid for p in procs[1:]}}
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
        log.close()


@pytest.fixture(scope='module')
def remote_run(remote, tmp_path_factory):
    out = str(tmp_path_factory.mktemp('remote'))
    proc = subprocess.run([sys.executable, '-m', 'isph_twin.cli', 'ensemble', QUICK, '--out',
                           out, '--scheduler', remote['address'], '--no-progress'],
                          env=_env(), capture_output=True, text=True, timeout=400)
    return {'out': out, 'proc': proc}


def test_remote_cluster_runs_the_same_ensemble(remote, remote_run, local_run):
    proc, out = remote_run['proc'], remote_run['out']
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert 'ran 4 member(s), 0 already done, on 2 worker(s)' in proc.stdout
    assert 'kamaishi: 4 of 4 members completed' in proc.stdout
    run = _json(os.path.join(out, 'runs.json'))[-1]
    assert run['scheduler'] == remote['address'] and not run['local']
    pids = {_json(p)['pid'] for p in glob.glob(os.path.join(out, '*', 'attempt.json'))}
    assert pids and pids <= remote['worker_pids']          # the members ran in those processes
    here, there = _summaries(local_run['out']), _summaries(out)
    assert sorted(here) == sorted(there)
    for k in here:                  # the model is deterministic: same member, same answer
        assert there[k]['scour'] == here[k]['scour'], k
        assert there[k]['steps'] == here[k]['steps'], k


def test_resume_runs_only_the_members_without_a_summary(remote, local_run, tmp_path):
    from distributed import Client
    from isph_twin.ensemble import engine
    out = str(tmp_path / 'resumed')
    shutil.copytree(local_run['out'], out)
    os.remove(os.path.join(out, 'kamaishi-000', 'summary.json'))
    with open(os.path.join(out, 'kamaishi-003', 'summary.json'), 'w') as f:
        f.write('{"status": "ok", "cut sho')                 # a run killed while writing it
    kept = {k: os.path.getmtime(os.path.join(out, k, 'summary.json'))
            for k in ('kamaishi-001', 'kamaishi-002')}
    with Client(remote['address'], timeout='60s') as client:
        res = engine.run_ensemble(local_run['spec'], out, client=client, progress=False,
                                  echo=lambda msg: None)
    assert res['ran'] == 2 and res['skipped'] == 2
    assert sorted(r['name'] for r in res['reports']) == ['kamaishi-000', 'kamaishi-003']
    for k, mtime in kept.items():
        assert os.path.getmtime(os.path.join(out, k, 'summary.json')) == mtime
    assert res['ensemble']['completed'] == 4
    before = _json(os.path.join(local_run['out'], 'ensemble.json'))['storms']['kamaishi']
    assert res['ensemble']['storms']['kamaishi']['outcomes'] == before['outcomes']
    assert [r['ran'] for r in _json(os.path.join(out, 'runs.json'))] == [4, 2]


def test_a_member_that_fails_is_recorded_and_the_others_go_on(remote, tmp_path):
    from distributed import Client
    from isph_twin.ensemble import engine
    # the 6-m crest is no whole number of 0.35-m spacings: that member cannot be built
    doc = _quick_doc(grid={'solver.dx': [0.3, 0.35]})
    doc['storms'][0]['duration'] = 0.5
    spec = ens_spec.normalize(doc, CONFIG)
    out = str(tmp_path / 'failing')
    with Client(remote['address'], timeout='60s') as client:
        res = engine.run_ensemble(spec, out, client=client, progress=False,
                                  echo=lambda msg: None)
    assert res['counts'] == {'ok': 1, 'error': 1}
    fail = _json(os.path.join(out, 'kamaishi-001', 'failure.json'))
    assert fail['status'] == 'error' and 'crest_height' in fail['message']
    st = res['ensemble']['storms']['kamaishi']
    assert st['completed'] == 1 and st['not_completed']['kamaishi-001']['status'] == 'error'
    assert os.path.exists(os.path.join(out, 'kamaishi-000', 'summary.json'))


def test_progress_bar_counts_done_running_failed(monkeypatch, capsys):
    import tqdm
    from isph_twin.ensemble import engine

    class Shown(tqdm.tqdm):                 # as on a terminal (pytest's stderr is none)
        def __init__(self, *args, **kwargs):
            kwargs['disable'] = False
            super().__init__(*args, **kwargs)

    monkeypatch.setattr(tqdm, 'tqdm', Shown)
    bar = engine._Progress(3, 1, True, echo=None)
    bar.set_running(2)
    bar.finished('kamaishi-001', 'ok', None, 1.5, 4.0)
    bar.finished('kamaishi-002', 'error', 'ValueError: boom', None, None)
    bar.close()
    err = capsys.readouterr().err
    assert 'member kamaishi-001: ok, max scour 1.5 m, 4.0 s' in err
    assert 'member kamaishi-002: error: ValueError: boom' in err
    assert 'ensemble: 2/3 done' in err and 'running 2, failed 1, 1 done before' in err
    assert 'running 0, failed 1' in err


def _fake_member(out, name, status, depth, factor, loads=None, failure=None):
    """A member folder as the runner and run_member leave it (no run)."""
    from isph_twin.ensemble.member import record_failure
    from isph_twin.ensemble.member import write_json
    d = os.path.join(out, name)
    os.makedirs(d)
    write_json(os.path.join(d, 'member.json'), {
        'name': name, 'storm': 'surge', 'index': 0, 'bag': 'b', 'bag_start': 0.0,
        'duration': 1.0, 'perturbation': {'forcing.factor': factor}})
    if failure is not None:
        record_failure(d, 'error', failure)
        return
    s = {'status': status, 'message': None if status == 'ok' else 'went wrong',
         'duration': 1.0, 'config': {'output_interval': 0.5}, 'wall_time_s': 1.0,
         'scour': {'max_depth': depth, 'max_ridge': 0.0, 'width_at_half_depth': None,
                   'x_at_max': 1.0, 'bottom_reached': False}}
    if loads is not None:
        s['loads'] = loads
    write_json(os.path.join(d, 'summary.json'), s)
    with open(os.path.join(d, 'series.csv'), 'w') as f:
        f.write('t,max_depth\n0.0,0.0\n0.5004,' + repr(depth / 2) + '\n1.0003,' + repr(depth)
                + '\n')
    with open(os.path.join(d, 'profile.csv'), 'w') as f:
        f.write('x,zb0,zb,scour_depth\n0.5,0.0,' + repr(-depth) + ',' + repr(depth) + '\n')


def test_aggregate_takes_any_loads_and_leaves_out_what_did_not_complete(tmp_path):
    """The wall load / exit-gradient maxima are aggregated generically when a case writes
    them; diverged and errored members are listed with their message, not counted."""
    from isph_twin.ensemble.aggregate import aggregate
    out = str(tmp_path)
    depths = [0.1, 0.4, 0.2, 0.8, 0.3]
    for k, dep in enumerate(depths):
        _fake_member(out, f'surge-{k:03d}', 'ok' if k != 2 else 'degraded', dep, 1.0 + 0.1 * k,
                     loads={'wall': {'force_max': 1000.0 * dep, 'flag': True},
                            'exit_gradient_max': dep / 4})
    _fake_member(out, 'surge-005', 'diverged', 9.0, 2.0)
    _fake_member(out, 'surge-006', None, None, 2.1, failure='ValueError: no fluid')
    doc = aggregate(out, plots=False)
    st = doc['storms']['surge']
    assert doc['counts'] == {'ok': 4, 'degraded': 1, 'diverged': 1, 'error': 1}
    assert st['completed'] == 5 and set(st['not_completed']) == {'surge-005', 'surge-006'}
    assert st['not_completed']['surge-006'] == {'status': 'error',
                                                'message': 'ValueError: no fluid'}
    force = st['outcomes']['loads.wall.force_max']
    assert force['median'] == pytest.approx(1000.0 * np.median(depths))
    assert force['p90'] == pytest.approx(1000.0 * np.percentile(depths, 90))
    assert st['outcomes']['loads.exit_gradient_max']['max'] == pytest.approx(0.2)
    assert 'loads.wall.flag' not in st['outcomes']               # a bool is not a load
    assert st['outcomes']['scour.width_at_half_depth']['n'] == 0
    tb = st['max_depth_over_time']
    assert tb['t'] == [0.0, 0.5, 1.0] and tb['max'] == [0.0, 0.4, 0.8]
    assert tb['median'][-1] == pytest.approx(np.median(depths))
    assert st['final_profile']['scour_depth']['min'] == [0.1]
    rho = st['sensitivity']['scour.max_depth'][0]
    from scipy.stats import spearmanr
    assert rho['spearman'] == pytest.approx(spearmanr([1.0, 1.1, 1.2, 1.3, 1.4],
                                                      depths).statistic)
