"""Run an ensemble on Dask (``dask.distributed``): a LocalCluster sized to the machine, or an
existing cluster at a scheduler address.

:func:`run_ensemble` plans the members of a spec (:mod:`isph_twin.ensemble.spec`), writes their
``member.json``, submits every member without a summary as one task
(:func:`isph_twin.ensemble.member.run_member`), shows the progress (members done, running,
failed; time left), records a member that could not run in its ``failure.json`` and rebuilds
``ensemble.json`` at the end (:func:`isph_twin.ensemble.aggregate.aggregate`).

- Local: ``LocalCluster(n_workers=N, threads_per_worker=1, processes=True)``, N the CPUs this
  process may use; each worker gets ``NUMBA_NUM_THREADS=1`` (and one BLAS/OpenMP thread) and
  the parent's ``NUMBA_CACHE_DIR``, ``NUMBA_THREADING_LAYER`` and ``PYTHONPATH``.
- Remote: ``Client(ADDRESS)`` of a cluster started with ``dask scheduler`` and ``dask worker``
  (or dask-jobqueue, dask-kubernetes ...); the workers must import isph_twin and see the spec's
  bags and the output folder at the same paths (a shared file system).

A lost worker (killed, out of memory) is Dask's to handle: the scheduler runs its task again on
another worker, up to ``distributed.scheduler.allowed-failures`` times, and then reports
KilledWorker, which is recorded as the member's failure (status 'lost'); the other members go
on. An exception inside a run is recorded by the member itself (status 'error').

Dask is imported here and nowhere below this ring.
"""

import json
import logging
import os
import sys
import time
import uuid

from isph_twin.ensemble import member as mem
from isph_twin.ensemble.aggregate import aggregate
from isph_twin.ensemble.spec import members as plan_members

RUNS_FILE = 'runs.json'
SPEC_FILE = 'spec.json'


class EnsembleError(RuntimeError):
    """An ensemble that cannot start (an output folder of another spec, no workers)."""


def local_worker_count():
    """The CPUs this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


def worker_env():
    """Environment of a local worker: one numba / OpenMP / BLAS thread, the parent's numba
    cache and threading layer and its PYTHONPATH."""
    env = {'NUMBA_NUM_THREADS': '1', 'OMP_NUM_THREADS': '1', 'OPENBLAS_NUM_THREADS': '1',
           'MKL_NUM_THREADS': '1'}
    for k in ('NUMBA_CACHE_DIR', 'NUMBA_THREADING_LAYER', 'PYTHONPATH'):
        if os.environ.get(k):
            env[k] = os.environ[k]
    return env


def _canonical(doc):
    return json.loads(json.dumps(doc))


def prepare(spec, out_dir):
    """Create ``out_dir`` and a folder with ``member.json`` for every member of ``spec``;
    returns the planned members (each with its ``dir``). EnsembleError when a member folder
    holds another plan (an output folder of another spec: give another --out)."""
    os.makedirs(out_dir, exist_ok=True)
    planned = plan_members(spec)
    for m in planned:
        d = os.path.join(out_dir, m['name'])
        doc = _canonical(m)
        old = mem.read_member(d)
        if old is not None and old != doc:
            diff = sorted(k for k in set(old) | set(doc) if old.get(k) != doc.get(k))
            raise EnsembleError(f'{d} holds member {old.get("name")!r} of another ensemble '
                                f'(differs in {", ".join(diff)}); give another --out or '
                                'remove it')
        os.makedirs(d, exist_ok=True)
        if old is None:
            mem.write_json(os.path.join(d, mem.MEMBER_FILE), doc)
        m['dir'] = os.path.abspath(d)
    mem.write_json(os.path.join(out_dir, SPEC_FILE), _canonical(spec))
    return planned


def _append_run(out_dir, info):
    path = os.path.join(out_dir, RUNS_FILE)
    try:
        with open(path, encoding='utf-8') as f:
            runs = json.load(f)
    except (OSError, ValueError):
        runs = []
    runs.append(info)
    mem.write_json(path, runs)


class _Progress:
    """A tqdm bar of members (done / running / failed, time left) and one line per finished
    member."""

    def __init__(self, total, skipped, enabled, echo):
        from tqdm import tqdm
        self.echo = echo
        self.bar = tqdm(total=total, desc='ensemble', unit='member', file=sys.stderr,
                        disable=None if enabled else True, mininterval=0.5,
                        bar_format='{desc}: {n}/{total} done {bar} [{elapsed}<{remaining}]'
                                   '{postfix}')
        self.skipped = skipped
        self.failed = 0
        self.running = 0

    def _postfix(self):
        self.bar.set_postfix_str(f'running {self.running}, failed {self.failed}'
                                 + (f', {self.skipped} done before' if self.skipped else ''))

    def set_running(self, n):
        if n != self.running:
            self.running = n
            self._postfix()

    def finished(self, name, status, message, max_depth, wall_s):
        ok = status in mem.COMPLETED
        self.failed += not ok
        depth = f', max scour {max_depth:.3g} m' if isinstance(max_depth, float) else ''
        wall = f', {wall_s:.1f} s' if isinstance(wall_s, float) else ''
        line = f'member {name}: {status}{depth}{wall}' + ('' if ok or not message else
                                                          f': {message}')
        if self.bar.disable:
            self.echo(line)
        else:
            self.bar.write(line, file=sys.stderr)
        self.bar.update(1)
        self._postfix()

    def close(self):
        self.set_running(0)
        self.bar.close()


def _running(client, keys):
    """Members being processed now: the tasks the scheduler has on workers, at most one per
    worker thread."""
    try:
        nthreads = client.nthreads()
        n = 0
        for worker, tasks in client.processing().items():
            n += min(len([k for k in tasks if k in keys]), nthreads.get(worker, 1))
        return n
    except Exception:       # a scheduler that is restarting a worker; the next poll tells
        return None


def open_client(scheduler=None, workers=None, wait_s=60.0):
    """(client, cluster or None): a Client of the cluster at ``scheduler``, else of a new
    LocalCluster of ``workers`` processes (default: the CPUs this process may use)."""
    from distributed import Client
    from distributed import LocalCluster
    # the scheduler's and nannies' INFO lines (start, connect, close) are not the user's news
    logging.getLogger('distributed').setLevel(logging.WARNING)
    if scheduler:
        try:
            client = Client(scheduler, timeout=f'{wait_s:g}s')
        except (OSError, TimeoutError) as e:
            raise EnsembleError(f'cannot reach the Dask scheduler at {scheduler}: {e}') from None
        try:
            client.wait_for_workers(1, timeout=wait_s)
        except TimeoutError:
            client.close()
            raise EnsembleError(f'the scheduler at {scheduler} has no worker after {wait_s:g} '
                                's (start some with: dask worker {scheduler} --nthreads 1)'
                                ) from None
        return client, None
    n = workers or local_worker_count()
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                           env=worker_env(), dashboard_address=None,
                           silence_logs=logging.ERROR)
    return Client(cluster), cluster


def run_members(client, planned, progress=True, echo=None, retries=1):
    """Run every planned member without a summary on ``client``; returns (ran, skipped,
    reports). A member whose task ends in an exception (KilledWorker after repeated lost
    workers, a cancelled task) gets a failure.json; the others go on."""
    from distributed import KilledWorker
    echo = echo or (lambda msg: print(msg, file=sys.stderr, flush=True))
    todo = [m for m in planned if mem.read_summary(m['dir']) is None]
    skipped = len(planned) - len(todo)
    token = uuid.uuid4().hex[:8]
    futures = {}
    for m in todo:
        spec = {k: v for k, v in m.items() if k != 'dir'}
        f = client.submit(mem.run_member, spec, m['dir'], key=f'isph-member-{m["name"]}-{token}',
                          pure=False, retries=retries)
        futures[f] = m
    keys = {f.key for f in futures}
    bar = _Progress(len(todo), skipped, progress, echo)
    reports = []
    pending = set(futures)
    last_poll = 0.0
    try:
        while pending:
            done = [f for f in pending if f.done()]
            for f in done:
                pending.discard(f)
                m = futures[f]
                try:
                    rep = f.result()
                except KilledWorker as e:
                    rep = {'name': m['name'], 'status': 'lost', 'wall_s': None,
                           'max_depth': None,
                           'message': f'its worker was lost repeatedly (KilledWorker: {e})'}
                    mem.record_failure(m['dir'], 'lost', rep['message'])
                except BaseException as e:
                    if isinstance(e, KeyboardInterrupt):
                        raise
                    rep = {'name': m['name'], 'status': 'error', 'wall_s': None,
                           'max_depth': None, 'message': f'{type(e).__name__}: {e}'}
                    mem.record_failure(m['dir'], 'error', rep['message'])
                reports.append(rep)
                bar.finished(rep['name'], rep['status'], rep.get('message'),
                             rep.get('max_depth'), rep.get('wall_s'))
            now = time.monotonic()
            if pending and now - last_poll >= 1.0:
                last_poll = now
                n = _running(client, keys & {f.key for f in pending})
                if n is not None:
                    bar.set_running(n)
            if pending and not done:
                time.sleep(0.2)
    except BaseException:
        client.cancel(list(pending))
        raise
    finally:
        bar.close()
    return len(todo), skipped, reports


def run_ensemble(spec, out_dir, scheduler=None, workers=None, progress=True, echo=None,
                 client=None):
    """Run the ensemble ``spec`` (a normalized spec, :func:`isph_twin.ensemble.spec.load_spec`)
    into ``out_dir`` and aggregate it; returns {'ran', 'skipped', 'wall_s', 'workers',
    'scheduler', 'counts', 'ensemble', 'reports' (one per member run: name, status, message,
    wall_s, max_depth, pid)}. ``client``: an open Dask client to use (else one is
    opened from ``scheduler`` / ``workers`` and closed at the end)."""
    planned = prepare(spec, out_dir)
    cluster = None
    own = client is None
    if own and all(mem.read_summary(m['dir']) is not None for m in planned):
        # everything is done: no cluster to start
        ran, skipped, reports, wall, open_s, nworkers, address = (0, len(planned), [], 0.0,
                                                                  0.0, 0, None)
    else:
        t_open = time.perf_counter()
        if own:
            client, cluster = open_client(scheduler, workers)
        open_s = time.perf_counter() - t_open
        try:
            nworkers = len(client.scheduler_info(n_workers=-1)['workers'])
            address = client.scheduler.address
            t0 = time.perf_counter()
            ran, skipped, reports = run_members(client, planned, progress=progress, echo=echo)
            wall = time.perf_counter() - t0
        finally:
            if own:
                client.close()
                if cluster is not None:
                    cluster.close()
    doc = aggregate(out_dir)
    info = {'time': time.strftime('%Y-%m-%dT%H:%M:%S%z'), 'scheduler': address,
            'local': scheduler is None and own, 'workers': nworkers, 'ran': ran,
            'skipped': skipped, 'wall_s': wall, 'cluster_start_s': open_s,
            'statuses': {s: sum(1 for r in reports if r['status'] == s)
                         for s in sorted({r['status'] for r in reports})}}
    _append_run(out_dir, info)
    return dict(info, counts=doc['counts'], ensemble=doc, reports=reports)


def bench(spec, out_dir, worker_counts=(1, 2), echo=None):
    """Members per hour of ``spec`` on LocalClusters of each of ``worker_counts`` workers (a
    fresh folder and cluster each, so every member runs; the time is from the first submit to
    the last result and includes each worker's first numba load), and the scaling efficiency
    rate(N) / (N rate(1)). Writes ``out_dir/bench.json`` and returns it."""
    import platform

    def load():
        try:
            return list(os.getloadavg())
        except OSError:
            return None
    load_start = load()
    rows = []
    for n in worker_counts:
        d = os.path.join(out_dir, f'workers_{n}')
        if os.path.isdir(d) and any(os.scandir(d)):
            raise EnsembleError(f'{d} is not empty; the benchmark runs every member afresh')
        res = run_ensemble(spec, d, workers=n, progress=False, echo=echo)
        members = res['ran']
        rows.append({'workers': n, 'members': members, 'wall_s': res['wall_s'],
                     'cluster_start_s': res['cluster_start_s'],
                     'members_per_hour': 3600.0 * members / res['wall_s'],
                     'completed': res['ensemble']['completed']})
    base = rows[0]['members_per_hour'] / rows[0]['workers']
    for r in rows:
        r['efficiency'] = r['members_per_hour'] / (r['workers'] * base)
    doc = {'machine': {'cpus': local_worker_count(), 'platform': platform.platform(),
                       'processor': platform.processor() or platform.machine(),
                       'load_average_at_start': load_start, 'load_average_at_end': load()},
           'members': len(plan_members(spec)), 'storms': [s['name'] for s in spec['storms']],
           'rows': rows,
           'note': 'wall time from the first submit to the last result; each worker loads the '
                   'numba cache once (its first member is slower)'}
    mem.write_json(os.path.join(out_dir, 'bench.json'), doc)
    return doc
