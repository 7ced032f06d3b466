"""One ensemble member: an ordinary offline run in its own folder, and what its folder says.

:func:`run_member` is what a Dask worker executes. It builds the run exactly as ``isph-twin run
CASE --config FILE --set ... --bag BAG --bag-start S --duration D --out DIR`` does: the config
file, the member's parameter values validated by their declarations, the driving input from
the bag (:func:`isph_twin.offline.run_outputs.forcing_from_bag`, with ``forcing.factor``), then
:func:`isph_twin.offline.runner.run_case`, the one stepping loop, which writes ``config.yaml``
(every parameter of the member), ``summary.json``, ``series.csv``, ``profile.csv`` and the plots.

A member folder holds ``member.json`` (the plan: storm, bag window, perturbation; written before
the run), ``attempt.json`` (host, process and start of the latest attempt: after a lost worker,
which one it was) and, once run, ``summary.json`` (the run completed, diverged or failed inside
the model) or ``failure.json`` (an exception, or a worker lost more often than Dask retries). A
member whose ``summary.json`` reads back is done and is never run again (resume); one with only a
``failure.json`` is run again.

No Dask here (a worker imports this module; the engine owns the cluster).
"""

import json
import os
import socket
import time
import traceback

MEMBER_FILE = 'member.json'
ATTEMPT_FILE = 'attempt.json'
SUMMARY_FILE = 'summary.json'
FAILURE_FILE = 'failure.json'
COMPLETED = ('ok', 'degraded')     # a run that reached its duration (degraded: a check broke)


def _read_json(path):
    try:
        with open(path, 'r', encoding='utf-8') as f:
            return json.load(f)
    except (OSError, ValueError):
        return None


def write_json(path, doc):
    """Write ``doc`` as JSON through a temporary file and a rename (a reader never sees half a
    file, a killed writer leaves none)."""
    tmp = f'{path}.{os.getpid()}.tmp'
    with open(tmp, 'w', encoding='utf-8') as f:
        json.dump(doc, f, indent=2)
        f.write('\n')
    os.replace(tmp, path)


def read_summary(member_dir):
    """The member's summary.json as a dict, or None when it is missing or unreadable (a run
    killed while writing it)."""
    doc = _read_json(os.path.join(member_dir, SUMMARY_FILE))
    return doc if isinstance(doc, dict) and 'status' in doc else None


def read_member(member_dir):
    """member.json of a member folder, or None."""
    doc = _read_json(os.path.join(member_dir, MEMBER_FILE))
    return doc if isinstance(doc, dict) and 'name' in doc else None


def read_failure(member_dir):
    """failure.json of a member folder, or None."""
    doc = _read_json(os.path.join(member_dir, FAILURE_FILE))
    return doc if isinstance(doc, dict) else None


def outcome(member_dir):
    """(status, message) of a member folder: the run's own status from summary.json ('ok',
    'degraded', 'diverged', 'failed', 'interrupted'), else 'error' / 'lost' from failure.json,
    else 'missing'."""
    s = read_summary(member_dir)
    if s is not None:
        return s['status'], s.get('message')
    f = read_failure(member_dir)
    if f is not None:
        return f.get('status', 'error'), f.get('message')
    return 'missing', None


def record_failure(member_dir, status, message, detail=None):
    """Write failure.json: why a member has no summary ('error': an exception in the run;
    'lost': its worker died more often than Dask retries)."""
    os.makedirs(member_dir, exist_ok=True)
    write_json(os.path.join(member_dir, FAILURE_FILE),
               {'status': status, 'message': message, 'detail': detail,
                'time': time.strftime('%Y-%m-%dT%H:%M:%S%z')})


def member_config(member):
    """The flat, validated configuration of a member: its config file (or the defaults), then
    its parameter values, case and duration, as ``isph-twin run`` builds it."""
    from isph_twin import params
    cfg = (params.load_config(member['config']) if member.get('config') else
           params.defaults())
    cfg['case'] = member['case']
    for name, value in member['set'].items():
        cfg[name] = params.PARAMS[name].validate(value)
    cfg['duration'] = params.PARAMS['duration'].validate(member['duration'])
    return cfg


def run_member(member, member_dir):
    """Run one member into ``member_dir`` (on a worker); returns a small report: name, status,
    message, wall time, maximum scour depth. An exception in the run is caught and recorded in
    failure.json (status 'error'); a worker that dies takes the member with it, and Dask's
    scheduler runs it again elsewhere."""
    t0 = time.perf_counter()
    report = {'name': member['name'], 'status': 'error', 'message': None, 'wall_s': None,
              'max_depth': None, 'pid': os.getpid()}
    try:
        import numba
        numba.set_num_threads(1)        # one numba thread per worker, whatever the worker env
        from isph_twin.offline.run_outputs import driving_kind
        from isph_twin.offline.run_outputs import forcing_from_bag
        from isph_twin.offline.runner import run_case
        os.makedirs(member_dir, exist_ok=True)
        stale = os.path.join(member_dir, FAILURE_FILE)
        if os.path.exists(stale):
            os.remove(stale)
        write_json(os.path.join(member_dir, ATTEMPT_FILE),
                   {'host': socket.gethostname(), 'pid': os.getpid(),
                    'started': time.strftime('%Y-%m-%dT%H:%M:%S%z')})
        cfg = member_config(member)
        forcing, _ = forcing_from_bag(member['bag'], driving_kind(cfg),
                                      start=member['bag_start'], factor=cfg['forcing.factor'])
        summary = run_case(cfg, out_dir=member_dir, progress=False, forcing=forcing)
        report.update(status=summary['status'], message=summary.get('message'),
                      max_depth=summary.get('scour', {}).get('max_depth'))
    except Exception as e:      # any failure of one member is recorded, not raised
        msg = f'{type(e).__name__}: {" ".join(str(e).split())}'
        report['message'] = msg
        record_failure(member_dir, 'error', msg, traceback.format_exc(limit=8))
    report['wall_s'] = time.perf_counter() - t0
    return report
