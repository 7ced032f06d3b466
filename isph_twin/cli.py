"""``isph-twin``: run a case offline, benchmark the step, list parameters, write configs.

Top-level imports stay light (argparse, yaml); numba and the solver load inside the subcommands.
"""

import argparse
import json
import logging
import os
import sys

import yaml

from isph_twin import params
from isph_twin.params import default_config_path

PROG = 'isph-twin'
CASE_NAMES = tuple(params.PARAMS['case'].choices)
EXIT_OK, EXIT_DIVERGED, EXIT_USAGE, EXIT_DEGRADED, EXIT_INTERRUPTED = 0, 1, 2, 3, 130

CONFIG_SEARCH = ('config/CASE.yaml of the source tree (when run from a checkout), else '
                 'share/isph_twin/config/CASE.yaml of the installed package (ament index, '
                 'then sys.prefix), else all parameters at their defaults')


class UserError(Exception):
    """Bad input from the user: reported as one line, exit code 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        self.exit(EXIT_USAGE, f'{self.prog}: error: {message} (see {self.prog} --help)\n')


# ---------------------------------------------------------------------------------- configs
def _load_config(path):
    try:
        return params.load_config(path)
    except FileNotFoundError:
        raise UserError(f'config file not found: {path}') from None
    except (OSError, UnicodeDecodeError) as e:
        raise UserError(f'cannot read config file {path}: {e}') from None
    except ValueError as e:
        raise UserError(' '.join(str(e).split())) from None


def _names_in_file(path):
    """Dotted names a (valid) config file sets explicitly."""
    with open(path, 'r', encoding='utf-8') as f:
        doc = yaml.safe_load(f)
    for key in (params.NODE_NAME, '/' + params.NODE_NAME, '/**'):
        if key in doc:
            return set(params.flatten(doc[key]['ros__parameters'] or {}))
    return set()


def parse_set(item):
    """``NAME=VALUE`` -> (name, validated value); VALUE is read as a YAML scalar."""
    name, sep, text = item.partition('=')
    name = name.strip()
    if not sep or not name:
        raise UserError(f'--set expects NAME=VALUE, got {item!r}')
    if name not in params.PARAMS:
        raise UserError(f'--set {item}: unknown parameter {name!r} (see {PROG} params)')
    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError:
        value = text
    if isinstance(value, (dict, list)) or (value is None and text.strip() == ''):
        value = text
    p = params.PARAMS[name]
    if p.type is str:           # keep 'no', 'on', '1' ... as written
        value = text.strip()
    elif isinstance(value, str) and p.type in (int, float):
        try:                    # YAML 1.1 reads 1e-4 (no dot) as a string
            value = float(value)
        except ValueError:
            pass
    try:
        return name, p.validate(value)
    except ValueError as e:
        raise UserError(f'--set {item}: {e}') from None


def _fmt(v):
    if isinstance(v, bool):
        return 'true' if v else 'false'
    if isinstance(v, float):
        return repr(v)
    return str(v)


def _range(p, markdown=False):
    if p.choices:
        return ', '.join(f'`{c}`' if markdown else c for c in p.choices)
    if p.type is bool:
        return 'true, false'
    if p.lo is None and p.hi is None:
        return ''
    lo = '-inf' if p.lo is None else format(p.type(p.lo), 'g')
    hi = 'inf' if p.hi is None else format(p.type(p.hi), 'g')
    return f'[{lo}, {hi}]'


# ---------------------------------------------------------------------------------- commands
def cmd_run(args):
    case = args.case
    if case not in CASE_NAMES:
        raise UserError(f'unknown case {case!r}; known: {", ".join(CASE_NAMES)}')
    path = args.config if args.config is not None else default_config_path(case)
    if path is not None:
        cfg = _load_config(path)
        if cfg['case'] != case and 'case' in _names_in_file(path):
            print(f'{PROG}: note: {path} is for case {cfg["case"]!r}; running {case!r}',
                  file=sys.stderr)
    else:
        cfg = params.defaults()
    cfg['case'] = case
    for item in args.set or []:
        name, value = parse_set(item)
        if name == 'case' and value != case:
            raise UserError(f'--set case={value} contradicts CASE {case!r}')
        cfg[name] = value
    if args.duration is not None:
        try:
            cfg['duration'] = params.PARAMS['duration'].validate(args.duration)
        except ValueError as e:
            raise UserError(f'--duration: {e}') from None
    if args.checkpoint_dir is not None:
        cfg['checkpoint.dir'] = args.checkpoint_dir
    if args.resume is not None:
        if not os.path.exists(args.resume):
            raise UserError(f'--resume: {args.resume} does not exist')
        cfg['checkpoint.resume'] = args.resume
    forcing = _run_forcing(args, cfg)
    out_dir = args.out if args.out is not None else os.path.join('out', case)
    try:
        os.makedirs(out_dir, exist_ok=True)
    except OSError as e:
        raise UserError(f'cannot create output folder {out_dir}: {e.strerror}') from None
    sinks = _run_sinks(args, cfg, forcing)
    print(f'{PROG}: case {case}, config {path or "(defaults)"}, duration {cfg["duration"]:g} s, '
          f'output {out_dir}', file=sys.stderr)

    from isph_twin.io.shutdown import GracefulExit
    from isph_twin.params import ConfigError
    from isph_twin.offline.runner import run_case
    try:
        with GracefulExit(echo=lambda msg: print(f'{PROG}: {msg}', file=sys.stderr,
                                                 flush=True), interrupt=True) as stop:
            summary = run_case(cfg, out_dir=out_dir, progress=not args.no_progress,
                               forcing=forcing, sinks=sinks, stop=stop)
    except ConfigError as e:
        raise UserError(str(e)) from None
    finally:
        for s in sinks:
            s.close()
    _print_summary(summary, out_dir)
    for name, rep in summary.get('outputs', {}).items():
        if rep.get('errors'):
            print(f'{PROG}: warning: {name} output had {rep["errors"]} error(s), last: '
                  f'{rep["last_error"]}', file=sys.stderr)
    if summary['status'] in ('diverged', 'failed'):
        print(f'{PROG}: simulation {summary["status"]}: {summary["message"]}', file=sys.stderr)
        return EXIT_DIVERGED
    if summary['status'] == 'interrupted':
        print(f'{PROG}: {summary["message"]}', file=sys.stderr)
        return EXIT_INTERRUPTED
    if summary['status'] == 'degraded':
        print(f'{PROG}: simulation degraded: {summary["message"]}', file=sys.stderr)
        return EXIT_DEGRADED
    return EXIT_OK


def _warn_line(msg):
    print(f'{PROG}: {msg}' if msg.startswith('warning') else f'{PROG}: warning: {msg}',
          file=sys.stderr, flush=True)


def _run_forcing(args, cfg):
    """The forcing of ``run --bag`` (None without a bag); sets cfg['duration'] to the rest of
    the bag's record when --duration is not given."""
    if args.bag is None:
        if args.bag_start:
            raise UserError('--bag-start needs --bag')
        return None
    from isph_twin.io.bagio import BagError
    from isph_twin.offline.run_outputs import driving_kind
    from isph_twin.offline.run_outputs import forcing_from_bag
    kind = driving_kind(cfg)
    if kind is None:
        raise UserError(f'--bag drives a scour case (vertical_jet, seawall_overflow); case '
                        f'{cfg["case"]!r} takes no input')
    try:
        forcing, end = forcing_from_bag(args.bag, kind, start=args.bag_start,
                                        warn=_warn_line, factor=cfg['forcing.factor'])
    except BagError as e:
        raise UserError(str(e)) from None
    except ValueError as e:
        raise UserError(str(e)) from None
    except OSError as e:
        raise UserError(f'cannot read bag {args.bag}: {e}') from None
    if args.duration is None and end is not None:
        try:
            cfg['duration'] = params.PARAMS['duration'].validate(end)
        except ValueError as e:
            raise UserError(f'the record of {args.bag} is too long to run whole ({e}); give '
                            '--duration') from None
    d = forcing.describe()
    if d.get('topic'):
        print(f'{PROG}: forcing {kind} from {d["topic"]} of {args.bag}: {d["samples"]} samples, '
              f'model t = 0 at {args.bag_start:g} s after the first sample'
              + (f'; scale {d["scale"]}' if d.get('scale') else '')
              + (f'; values x {d["factor"]:g} (forcing.factor)' if d['factor'] != 1.0 else ''),
              file=sys.stderr)
    return forcing


def _run_sinks(args, cfg, forcing):
    """The MCAP and Rerun outputs of ``run`` (--mcap / record.dir, --rerun / rerun.file,
    --rerun-connect / rerun.connect)."""
    sinks = []
    mcap_dir = args.mcap or cfg.get('record.dir') or None
    rrd = args.rerun or cfg.get('rerun.file') or None
    url = args.rerun_connect or cfg.get('rerun.connect') or None
    if mcap_dir is not None:
        cfg['record.dir'] = mcap_dir
        if args.bag is not None:
            src = os.path.realpath(args.bag)
            src = src if os.path.isdir(src) else os.path.dirname(src)
            if os.path.realpath(mcap_dir) == src:
                raise UserError(f'--mcap {mcap_dir} is the folder of the input bag; choose '
                                'another one')
    if rrd is not None:
        cfg['rerun.file'] = rrd
    if url is not None:
        cfg['rerun.connect'] = url
    from isph_twin.io import sinks as io_sinks
    if rrd is not None or url is not None:
        try:
            sinks.append(io_sinks.RerunSink(cfg, path=rrd, connect=url))
        except ValueError as e:
            raise UserError(f'--rerun-connect: {e}') from None
        except OSError as e:
            raise UserError(f'cannot write {rrd}: {e.strerror or e}') from None
    if mcap_dir is not None:
        from isph_twin import __version__
        from isph_twin.io.record import RecordError
        info = {'case': cfg['case'], 'isph_twin_version': __version__,
                'duration': cfg['duration'],
                'stamps': 'header.stamp = log time = simulated time since the start of the run'}
        source = None
        if forcing is not None:
            d = forcing.describe()
            info.update({'bag': d['bag'], 'forcing_kind': d['kind'],
                         'forcing_topic': d.get('topic') or '(none: missing in the bag)',
                         'bag_start': d['bag_start'], 'bag_t0_ns': d['t0_ns'],
                         'model_t0_ns': d['model_t0_ns']})
            source = d.get('bag_metadata', {}).get(io_sinks.BAG_RECORD)
        try:
            sinks.append(io_sinks.McapSink(cfg, mcap_dir, run_info=info,
                                           source_metadata=source))
        except RecordError as e:
            for s in sinks:
                s.close()
            raise UserError(f'--mcap: {e}') from None
    return sinks


def _g(v, fmt='.4g'):
    return 'n/a' if v is None else format(v, fmt)


def _print_summary(s, out_dir):
    print(f'{s["case"]}: {s["status"]}, t = {_g(s["simulated_time"])} s in {s["steps"]} steps, '
          f'{s["particles"]} particles ({s["fluid_particles"]} fluid)')
    print(f'  wall {_g(s["wall_time_s"], ".1f")} s, real-time factor '
          f'{_g(s["real_time_factor"], ".3g")}, {_g(s["particle_steps_per_s"], ".3g")} '
          f'particle-steps/s, PPE iterations mean {_g(s["ppe_iterations_mean"], ".1f")} '
          f'max {_g(s["ppe_iterations_max"], "d")}')
    print('  final: ' + ', '.join(f'{k} = {_g(v)}' if isinstance(v, (int, float)) else
                                  f'{k} = {v}' for k, v in s['final'].items()))
    if 'scour' in s:
        sc = s['scour']
        least = 'at least ' if sc.get('bottom_reached') else ''
        err = sc.get('resolution_error')
        err = (f' +- {_g(err)} m (resolution)' if err else ' (resolution error not estimated)')
        print(f'  scour: max depth {least}{_g(sc["max_depth"])} m{err} at x = '
              f'{_g(sc["x_at_max"])} m'
              f'{" (the hole reached the bottom of the sand layer)" if least else ""}, '
              f'ridge {_g(sc["max_ridge"])} m, idle {_g(sc["idle_time"])} s of simulated time')
    if 'forcing' in s:
        f = s['forcing']
        print(f'  forcing: {f["kind"]} from {f.get("topic") or "(none)"} of '
              f'{f.get("bag", f.get("source"))}, {f["samples"]} samples')
    ck = s.get('checks', {})
    if ck:
        print(f'  walls: {ck["checks"]["wall_crossings"]["worst"]} crossing(s), '
              f'{ck["wall_guard_corrections"]} wall-guard correction(s); '
              f'{s.get("particles_left", 0)} particle(s) left the open domain')
    w = s['warnings']
    if w['count']:
        print(f'  warnings: {w["count"]} in {w["steps_with_warnings"]} steps '
              f'({len(w["by_kind"])} kinds; see summary.json)')
    print(f'  outputs: {out_dir}')
    outs = s.get('outputs', {})
    if 'mcap' in outs:
        m = outs['mcap']
        print(f'  mcap: {m.get("dir")}, {_g(m.get("messages"), "d")} messages, '
              f'{_g((m.get("bytes") or 0) / 1e6, ".3g")} MB')
    if 'rerun' in outs:
        r = outs['rerun']
        print(f'  rerun: {r.get("file") or r.get("connect")}, {_g(r.get("logged"), "d")} '
              f'frames ({_g(r.get("dropped"), "d")} dropped)')


def cmd_bench(args):
    steps = args.steps if args.steps is not None else (100 if args.case else 20)
    if (any(n < 1 for n in args.particles) or steps < 1 or args.warmup < 0
            or args.repeats < 1
            or (args.warmup_time is not None and not args.warmup_time >= 0.0)):
        raise UserError('--particles must be >= 1, --steps >= 1, --repeats >= 1, --warmup >= 0 '
                        'and --warmup-time >= 0')
    from isph_twin.offline import bench as bm
    warmup_s = bm.CASE_WARMUP_S if args.warmup_time is None else args.warmup_time

    def log(msg):
        print(msg, file=sys.stderr, flush=True)

    if args.case:
        if not os.path.isfile(args.case):
            raise UserError(f'--case: no configuration file {args.case!r}')
        doc = bm.bench_case(args.case, steps=steps, repeats=args.repeats,
                            warmup_s=warmup_s, log=log)
        table = bm.format_case_table
    else:
        doc = bm.bench(tuple(args.particles), steps=steps, warmup=args.warmup, log=log,
                       repeats=args.repeats)
        table = bm.format_table
    if args.json:
        json.dump(doc, sys.stdout, indent=2)
        sys.stdout.write('\n')
    else:
        print(table(doc))
    return EXIT_OK


def params_markdown():
    lines = ['| name | unit | default | range / choices | description |',
             '| --- | --- | --- | --- | --- |']
    for p in params.PARAMS.values():
        desc = p.description.replace('|', '\\|')
        lines.append(f'| `{p.name}` | {p.unit} | `{_fmt(p.default)}` | {_range(p, True)} | '
                     f'{desc} |')
    return '\n'.join(lines)


def params_text():
    import textwrap
    lines = []
    for p in params.PARAMS.values():
        rng = _range(p)
        lines.append(f'{p.name} [{p.unit}] = {_fmt(p.default)}' + (f'   {rng}' if rng else ''))
        lines += textwrap.wrap(p.description, 92, initial_indent='    ',
                               subsequent_indent='    ')
    return '\n'.join(lines)


def cmd_params(args):
    print(params_markdown() if args.markdown else params_text())
    return EXIT_OK


def default_config_text(case):
    values = params.defaults()
    values['case'] = case
    head = (f'# isph_twin parameters for case {case!r}, every one at its default\n'
            f'# (written by `{PROG} config {case}`; `{PROG} params` describes them).\n'
            f'# ROS 2 parameter-file layout: node name, ros__parameters, nested names.\n')
    return head + params.dump_config(values)


def cmd_config(args):
    if args.case not in CASE_NAMES:
        raise UserError(f'unknown case {args.case!r}; known: {", ".join(CASE_NAMES)}')
    text = default_config_text(args.case)
    if args.output in (None, '-'):
        sys.stdout.write(text)
        return EXIT_OK
    try:
        with open(args.output, 'w', encoding='utf-8') as f:
            f.write(text)
    except OSError as e:
        raise UserError(f'cannot write {args.output}: {e.strerror}') from None
    print(args.output)
    return EXIT_OK


def cmd_mcap2rrd(args):
    if args.fps < 0:
        raise UserError('--fps must be >= 0')
    if args.dx is not None and not args.dx > 0:
        raise UserError('--dx must be > 0')
    from isph_twin.io.mcap2rrd import BagError
    from isph_twin.io.mcap2rrd import convert
    try:
        doc = convert(args.bag, args.out, fps=args.fps, color_by=args.color_by, dx=args.dx)
    except BagError as e:
        raise UserError(str(e)) from None
    except OSError as e:
        raise UserError(f'cannot convert {args.bag}: {e}') from None
    msgs = ', '.join(f'{k} {v}' for k, v in doc['messages'].items())
    print(f'{doc["out"]}: {doc["frames"]} particle frames (dx {doc["dx"]:.4g} m) from {msgs}')
    if doc['errors']:
        print(f'{PROG}: {doc["errors"]} frames could not be written: {doc["last_error"]}',
              file=sys.stderr)
        return EXIT_DIVERGED
    return EXIT_OK


def _default_bags_dir():
    """``bags/`` of the source tree when run from a checkout, else ``bags`` here."""
    src = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    if os.path.isfile(os.path.join(src, 'package.xml')) and os.path.isfile(
            os.path.join(src, 'setup.py')):
        return os.path.join(src, 'bags')
    return 'bags'


def cmd_make_bag(args):
    from isph_twin.io import bags
    from isph_twin.io.record import RecordError
    names = list(bags.BAG_NAMES) if 'all' in args.names else args.names
    for n in names:
        if n not in bags.BUILDERS:
            raise UserError(f'unknown bag {n!r}; known: {", ".join(bags.BAG_NAMES)}, all')
    out = args.out if args.out is not None else _default_bags_dir()
    code = EXIT_OK
    for n in names:
        try:
            if args.check:
                diffs = bags.check(n, out)
                for d in diffs:
                    print(f'{PROG}: {d}', file=sys.stderr)
                print(f'{os.path.join(out, n)}: ' + ('differs from a rebuild' if diffs
                                                     else 'identical to a rebuild'))
                code = EXIT_DIVERGED if diffs else code
            else:
                print(bags.build(n, out))
        except (RecordError, OSError) as e:
            raise UserError(f'make-bag {n}: {e}') from None
    return code


def cmd_replay(args):
    from isph_twin.io.bagio import BagError
    from isph_twin.ros.replay import ReplayError
    from isph_twin.ros.replay import replay

    def log(msg):
        print(f'{PROG}: {msg}', file=sys.stderr, flush=True)

    try:
        _, stopped = replay(args.bag, rate=args.rate, start=args.start, duration=args.duration,
                            loop=args.loop, clock=args.clock, topics=args.topics,
                            remap=args.remap, wait_subscribers=args.wait_subscribers,
                            delay=args.delay, log=log)
    except (BagError, ReplayError) as e:
        raise UserError(str(e)) from None
    return EXIT_INTERRUPTED if stopped else EXIT_OK


def _ros_string(name, value):
    """``-p NAME:='VALUE'``: quoted so that ROS reads the value as a string (a path such as
    ``1`` or ``true`` would otherwise become a number or a bool)."""
    return ['-p', f"{name}:='" + str(value).replace("'", "''") + "'"]


NODE_OPTIONS = (('mcap', 'record.dir'), ('rerun', 'rerun.file'),
                ('rerun_connect', 'rerun.connect'), ('resume', 'checkpoint.resume'),
                ('checkpoint_dir', 'checkpoint.dir'))


def node_ros_args(args):
    """The ROS arguments of ``isph-twin node``: the user's --ros-args, then a -p for each of
    --mcap, --rerun, --rerun-connect, --resume, --checkpoint-dir (so that these win)."""
    items = list(args.ros_args) if args.ros_args is not None else []
    for opt, name in NODE_OPTIONS:
        value = getattr(args, opt, None)
        if value is not None:
            items += _ros_string(name, value)
    return ['--ros-args', *items] if items else []


def cmd_node(args):
    from isph_twin.ros.node import ros_argv
    from isph_twin.ros.node import run
    if args.config is not None and not os.path.isfile(args.config):
        raise UserError(f'config file not found: {args.config}')
    if args.resume is not None and not os.path.exists(args.resume):
        raise UserError(f'--resume: {args.resume} does not exist')
    return run(ros_argv(f'{PROG} node', node_ros_args(args), args.config),
               prog=f'{PROG} node')


def cmd_recover(args):
    from isph_twin.io.bagio import BagError
    from isph_twin.io.record import RecordError
    from isph_twin.io.recover import recover
    try:
        rep = recover(args.src, args.out, args.name, compression=args.compression,
                      overwrite=args.overwrite, warn=_warn_line)
    except (BagError, RecordError) as e:
        raise UserError(str(e)) from None
    except OSError as e:
        raise UserError(f'cannot recover {args.src}: {e}') from None
    print(json.dumps({k: rep[k] for k in ('path', 'messages', 'topics', 'listed_messages')}))
    return EXIT_OK


def _band_line(name, st):
    o = st['outcomes'].get('scour.max_depth') or {}
    if not o.get('n'):
        return f'{name}: {st["completed"]} of {st["members"]} members completed'
    most = st['most_influential'].get('scour.max_depth')
    rho = next((r['spearman'] for r in st['sensitivity'].get('scour.max_depth', [])
                if r['perturbation'] == most), None)
    return (f'{name}: {st["completed"]} of {st["members"]} members completed; max scour depth '
            f'median {o["median"]:.3g} m, p10-p90 {o["p10"]:.3g}-{o["p90"]:.3g} m, min-max '
            f'{o["min"]:.3g}-{o["max"]:.3g} m'
            + (f' ({st["bottom_reached"]} reached the bottom of the sand: at least)'
               if st['bottom_reached'] else '')
            + (f'; most influential: {most} (Spearman {rho:+.2f})' if most else ''))


def _ensemble_report(doc):
    for name, st in doc['storms'].items():
        print(_band_line(name, st))
        for member, why in st['not_completed'].items():
            msg = f': {why["message"]}' if why['message'] else ''
            print(f'  {member}: {why["status"]}{msg}')
    print(f'  outputs: {os.path.join(doc["dir"], "ensemble.json")}')


def cmd_ensemble(args):
    """isph-twin ensemble: run (or --aggregate, or --bench) a storm ensemble on Dask."""
    if args.workers is not None and args.workers < 1:
        raise UserError('--workers must be >= 1')
    if args.aggregate is not None:
        if args.spec is not None or args.out is not None or args.scheduler or args.bench:
            raise UserError('--aggregate DIR takes no SPEC, --out, --scheduler or --bench')
        from isph_twin.ensemble.aggregate import aggregate
        from isph_twin.ensemble.aggregate import AggregateError
        try:
            doc = aggregate(args.aggregate)
        except AggregateError as e:
            raise UserError(str(e)) from None
        _ensemble_report(doc)
        return EXIT_OK
    if args.spec is None or args.out is None:
        raise UserError('give SPEC.yaml and --out DIR (or --aggregate DIR)')
    if args.scheduler and args.workers is not None:
        raise UserError('--workers sizes the local cluster; a --scheduler has its own workers')
    if args.scheduler and args.bench:
        raise UserError('--bench times local clusters of 1 and --workers workers; no '
                        '--scheduler')
    from isph_twin.ensemble.spec import load_spec
    from isph_twin.ensemble.spec import SpecError
    try:
        spec = load_spec(args.spec)
    except FileNotFoundError:
        raise UserError(f'spec file not found: {args.spec}') from None
    except OSError as e:
        raise UserError(f'cannot read spec file {args.spec}: {e}') from None
    except SpecError as e:
        raise UserError(str(e)) from None
    from isph_twin.ensemble import engine
    try:
        if args.bench:
            n = args.workers or engine.local_worker_count()
            doc = engine.bench(spec, args.out, worker_counts=(1, n) if n > 1 else (1,))
            json.dump(doc, sys.stdout, indent=2)
            sys.stdout.write('\n')
            return EXIT_OK
        print(f'{PROG}: ensemble {args.spec}: {len(spec["samples"]) * len(spec["storms"])} '
              f'members ({spec["sampling"]}), output {args.out}, '
              + (f'scheduler {args.scheduler}' if args.scheduler else
                 f'local cluster of {args.workers or engine.local_worker_count()} workers'),
              file=sys.stderr, flush=True)
        res = engine.run_ensemble(spec, args.out, scheduler=args.scheduler,
                                  workers=args.workers, progress=not args.no_progress)
    except engine.EnsembleError as e:
        raise UserError(str(e)) from None
    print(f'ran {res["ran"]} member(s), {res["skipped"]} already done, on {res["workers"]} '
          f'worker(s) in {res["wall_s"]:.1f} s')
    _ensemble_report(res['ensemble'])
    doc = res['ensemble']
    if doc['completed'] < doc['members']:
        print(f'{PROG}: {doc["members"] - doc["completed"]} of {doc["members"]} members did not '
              'complete (see ensemble.json; run again to retry those without a summary)',
              file=sys.stderr)
        return EXIT_DIVERGED
    return EXIT_OK


# ---------------------------------------------------------------------------------- parser
def build_parser():
    parser = _Parser(prog=PROG, description='Stabilised ISPH digital twin: offline runs, '
                     'benchmark, parameters and config files.')
    from isph_twin import __version__
    parser.add_argument('--version', action='version', version=f'%(prog)s {__version__}')
    sub = parser.add_subparsers(dest='command', required=True, metavar='COMMAND')

    p = sub.add_parser('run', help='run a case and write summary, series and plots',
                       description='Run CASE to its duration; write summary.json, series.csv, '
                       'config.yaml and PNG plots into the output folder; optionally drive a '
                       'scour case from a bag, record an MCAP bag and a Rerun recording. '
                       'Ctrl-C or SIGTERM stops after the current step and closes every '
                       'output. Exit code 0 on success, 1 if the simulation diverged or '
                       'failed, 2 on bad input, 130 when stopped.')
    p.add_argument('case', metavar='CASE', help='one of: ' + ', '.join(CASE_NAMES))
    p.add_argument('--config', metavar='FILE',
                   help='ros__parameters YAML file; default: ' + CONFIG_SEARCH)
    p.add_argument('--duration', type=float, metavar='S',
                   help='simulated time [s] (overrides duration of the config; with --bag '
                   'the default is the rest of the record in the bag)')
    p.add_argument('--out', metavar='DIR', help='output folder (default: out/CASE)')
    p.add_argument('--bag', metavar='BAG',
                   help='drive a scour case from this bag (folder or .mcap) without DDS, as '
                   'fast as it goes: /water_level or /inflow, whichever drives the case')
    p.add_argument('--bag-start', type=float, default=0.0, metavar='S',
                   help='model time 0 is S seconds after the first sample of the bag '
                   '(default 0)')
    p.add_argument('--mcap', metavar='DIR',
                   help='record inputs and outputs (the topics of the node) as a rosbag2 MCAP '
                   'bag in DIR (a bag already there is replaced)')
    p.add_argument('--rerun', metavar='FILE.rrd', help='write a Rerun recording')
    p.add_argument('--rerun-connect', metavar='URL',
                   help='stream to a running Rerun viewer, e.g. '
                   'rerun+http://127.0.0.1:9876/proxy (loopback only unless '
                   'rerun.allow_remote)')
    p.add_argument('--set', action='append', metavar='NAME=VALUE',
                   help='override one parameter (repeatable), e.g. --set solver.dx=0.005; '
                   'VALUE is read as YAML')
    p.add_argument('--checkpoint-dir', metavar='DIR',
                   help='scour cases: periodic checkpoints (checkpoint.every, wall time) and '
                   'one at the end into DIR')
    p.add_argument('--resume', metavar='CKPT|DIR',
                   help='scour cases: start from this checkpoint (or the newest in DIR) and '
                   'run on to the duration (give the same --bag and --bag-start)')
    p.add_argument('--no-progress', action='store_true', help='no progress bar')
    p.set_defaults(func=cmd_run)

    p = sub.add_parser('bench', help='time the ISPH step on the dam break at a few sizes, or a '
                       'twin configuration step',
                       description='Benchmark the step on the dam break: per size, warm-up '
                       'steps (untimed, numba compilation), then timed steps. With --case, '
                       'the whole twin step (bed update included) on a twin configuration '
                       'file after a simulated warm-up.')
    p.add_argument('--json', action='store_true', help='print one JSON document to stdout')
    p.add_argument('--particles', type=int, nargs='+', metavar='N',
                   default=[10000, 30000, 114000],
                   help='target particle counts, fluid + wall (default: 10000 30000 114000)')
    p.add_argument('--case', metavar='CONFIG',
                   help='benchmark the twin on this configuration file instead (e.g. '
                   'config/seawall_overflow_twin.yaml, config/vertical_jet_twin.yaml)')
    p.add_argument('--steps', type=int, default=None, metavar='N',
                   help='timed steps per block (default 20; 100 with --case)')
    p.add_argument('--repeats', type=int, default=1, metavar='R',
                   help='timed blocks; the figures are medians over them (default 1)')
    p.add_argument('--warmup', type=int, default=10, metavar='N',
                   help='untimed warm-up steps per size (default 10)')
    p.add_argument('--warmup-time', type=float, default=None, metavar='S',
                   help='with --case: untimed simulated seconds before timing (default 10: '
                   'the overflow of the seawall twin is established by then; after 2 s its '
                   'ground is still mostly dry)')
    p.set_defaults(func=cmd_bench)

    p = sub.add_parser('params', help='list every parameter',
                       description='List every declared parameter: name, unit, default, '
                       'range or choices, description.')
    p.add_argument('--markdown', action='store_true', help='as a markdown table')
    p.set_defaults(func=cmd_params)

    p = sub.add_parser('config', help='write a complete default config for a case',
                       description='Write every parameter at its default, with case set, in '
                       'the ROS 2 ros__parameters layout.')
    p.add_argument('case', metavar='CASE', help='one of: ' + ', '.join(CASE_NAMES))
    p.add_argument('-o', '--output', metavar='FILE', help='file to write (default: stdout)')
    p.set_defaults(func=cmd_config)

    p = sub.add_parser('mcap2rrd', help='turn a recorded run (MCAP) into a Rerun recording',
                       description='Convert an MCAP recorded by the twin (particles, '
                       'bed_profile, scour_depth, water_level, inflow, diagnostics) into an '
                       '.rrd with the entity layout and blueprint of the live view; open it with '
                       '`rerun OUT.rrd`.')
    p.add_argument('bag', metavar='BAG', help='MCAP file (ROS 2, cdr)')
    p.add_argument('out', metavar='OUT.rrd', help='Rerun recording to write')
    p.add_argument('--fps', type=float, default=0.0, metavar='F',
                   help='particle frames per simulated second (default 0: every cloud)')
    p.add_argument('--color-by', choices=('kind', 'speed', 'pressure'), default='kind',
                   help='particle colours (default kind)')
    p.add_argument('--dx', type=float, metavar='M',
                   help='particle spacing for the point radius (default: estimated)')
    p.set_defaults(func=cmd_mcap2rrd)

    p = sub.add_parser('make-bag', help='build the storm bags in bags/ from the raw records',
                       description='Build rosbag2 MCAP bags (folder with NAME_0.mcap, '
                       'metadata.yaml, README.md) from the raw storm records shipped in '
                       'isph_twin/data/storms; the output is byte-identical on every rebuild. '
                       'Exit code 1 if --check finds a difference.')
    p.add_argument('names', nargs='+', metavar='NAME',
                   help='bag(s) to build (kamaishi_2011, kamaishi_2011_lab, '
                   'charleston_hugo_1989, seaside_b1, akashi_saito_jet), or all')
    p.add_argument('--out', metavar='DIR',
                   help='folder that receives NAME/ (default: bags/ of the source tree)')
    p.add_argument('--check', action='store_true',
                   help='rebuild in a temporary folder and compare with DIR/NAME byte by byte')
    p.set_defaults(func=cmd_make_bag)

    p = sub.add_parser('replay', help='publish a bag over ROS 2 with its recorded timing',
                       description='Publish the messages of BAG (a bag folder or an .mcap '
                       'file, from this project or ros2 bag record -s mcap) at their recorded '
                       'spacing divided by the rate, optionally with /clock for nodes using '
                       'use_sim_time. Exit code 0 when done, 130 when interrupted, 2 on bad '
                       'input.')
    p.add_argument('bag', metavar='BAG', help='bag folder, its metadata.yaml, or an .mcap file')
    p.add_argument('--rate', type=float, default=1.0, metavar='R',
                   help='playback speed factor (default 1)')
    p.add_argument('--start', type=float, default=0.0, metavar='S',
                   help='start S seconds of bag time after the first message (default 0)')
    p.add_argument('--duration', type=float, metavar='D',
                   help='play D seconds of bag time (default: to the end)')
    p.add_argument('--loop', action='store_true', help='start again at the end, until Ctrl-C')
    p.add_argument('--clock', type=float, nargs='?', const=40.0, metavar='HZ',
                   help='publish /clock with the bag time, at HZ (default 40) and before '
                   'every message')
    p.add_argument('--topics', nargs='+', metavar='T', help='replay only these topics')
    p.add_argument('--remap', action='extend', nargs='+', metavar='FROM:=TO',
                   help='publish topic FROM as TO (repeatable)')
    p.add_argument('--wait-subscribers', type=float, nargs='?', const=10.0, metavar='S',
                   help='first wait (at most S s, default 10) for a subscriber on every topic')
    p.add_argument('--delay', type=float, default=0.0, metavar='S',
                   help='wait S seconds before each pass (default 0)')
    p.set_defaults(func=cmd_replay)

    p = sub.add_parser('node', help='run the ROS 2 twin node (water level / inflow in, scour '
                       'and point clouds out)',
                       description='Run the rclpy node isph_twin until Ctrl-C or SIGTERM. '
                       'Parameters: --config FILE, then the --params-file and -p arguments '
                       'after --ros-args (later ones win); without --config and without '
                       '--params-file it loads config/twin_node.yaml (vertical jet, twin '
                       'settings). Exit code 0 when stopped, 2 on bad parameters, 1 on failure.')
    p.add_argument('--config', metavar='FILE',
                   help='ros__parameters YAML file loaded first (lowest precedence)')
    p.add_argument('--mcap', metavar='DIR',
                   help='record the inputs as received and the outputs as published '
                   '(diagnostics included) as a rosbag2 MCAP bag in DIR (record.dir; DIR must '
                   'not hold a bag yet)')
    p.add_argument('--rerun', metavar='FILE.rrd', help='write a Rerun recording (rerun.file)')
    p.add_argument('--rerun-connect', metavar='URL',
                   help='stream to a running Rerun viewer (rerun.connect)')
    p.add_argument('--checkpoint-dir', metavar='DIR',
                   help='periodic checkpoints (checkpoint.every) and one at shutdown into DIR '
                   '(checkpoint.dir)')
    p.add_argument('--resume', metavar='CKPT|DIR',
                   help='start from this checkpoint, or the newest in DIR (checkpoint.resume)')
    p.add_argument('--ros-args', dest='ros_args', nargs=argparse.REMAINDER, metavar='ARG',
                   help='ROS arguments, e.g. --ros-args -p node.pacing:=free -r '
                   '__ns:=/twin --params-file FILE (last: it takes the rest of the line)')
    p.set_defaults(func=cmd_node)

    p = sub.add_parser('recover', help='rewrite a bag cut short into a complete MCAP bag',
                       description='Read the readable part of SRC (a bag folder or .mcap '
                       'whose recorder was killed) and write it as a complete rosbag2 MCAP bag '
                       'OUT/NAME (summary, footer, true metadata.yaml counts). Exit code 2 '
                       'when nothing is readable or the destination is refused.')
    p.add_argument('src', metavar='SRC', help='bag folder or .mcap file')
    p.add_argument('out', metavar='OUT', help='folder to create the recovered bag in')
    p.add_argument('--name', default=None, help='bag folder name (default SRC_recovered)')
    p.add_argument('--compression', default='zstd', choices=('zstd', 'lz4', 'none'))
    p.add_argument('--overwrite', action='store_true', help='replace a bag already there')
    p.set_defaults(func=cmd_recover)

    p = sub.add_parser('ensemble', help='run a storm ensemble on Dask and aggregate it',
                       description='Run every member of SPEC (a case, storms = bag windows, '
                       'perturbations as a grid or a Latin-hypercube sample; see the README, '
                       '"Storm ensembles") as an ordinary offline run in DIR/MEMBER/, on a local '
                       'Dask cluster (one process per CPU, one numba thread each) or on an '
                       'existing cluster (--scheduler); members with a summary are not run again. '
                       'Writes DIR/ensemble.json and DIR/STORM_band.png. Exit code 0 when '
                       'every member completed, 1 when some did not, 2 on bad input.')
    p.add_argument('spec', nargs='?', metavar='SPEC.yaml', help='ensemble spec')
    p.add_argument('--out', metavar='DIR', help='output folder (one folder per member)')
    p.add_argument('--scheduler', metavar='ADDRESS',
                   help='Dask scheduler of an existing cluster, e.g. tcp://HOST:8786 (default: '
                   'a LocalCluster on this machine)')
    p.add_argument('--workers', type=int, metavar='N',
                   help='processes of the local cluster (default: the CPUs available)')
    p.add_argument('--aggregate', metavar='DIR',
                   help='only rebuild DIR/ensemble.json and the figures from the member folders')
    p.add_argument('--bench', action='store_true',
                   help='time SPEC on local clusters of 1 and N (--workers) workers in '
                   'DIR/workers_1, DIR/workers_N; print members per hour and the scaling '
                   'efficiency as JSON (also DIR/bench.json)')
    p.add_argument('--no-progress', action='store_true', help='no progress bar')
    p.set_defaults(func=cmd_ensemble)
    return parser


def _exit_code(code):
    if code is None:
        return EXIT_OK
    return code if isinstance(code, int) else EXIT_USAGE


def main(argv=None):
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:         # --help, --version, usage errors
        return _exit_code(e.code)
    logging.basicConfig(format=f'{PROG}: %(message)s')
    try:
        return args.func(args)
    except UserError as e:
        print(f'{PROG}: error: {e}', file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print(f'{PROG}: interrupted', file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:         # e.g. `isph-twin params | head`
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 1


if __name__ == '__main__':
    sys.exit(main())
