"""The isph-twin command line: help, a short hydrostatic run, the benchmark, and one-line errors
(exit code 2, no traceback) for bad input.

Subprocesses run ``python -m isph_twin.cli`` from the repository root with the current
environment (numba cache dir and threading layer included).
"""

import csv
import json
import os
import subprocess
import sys

import pytest

from isph_twin import cli
from isph_twin import params

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CLI = [sys.executable, '-m', 'isph_twin.cli']
SMALL_TANK = ['--set', 'solver.dx=0.025', '--set', 'hydrostatic.width=0.2',
              '--set', 'hydrostatic.depth=0.2']
SUMMARY_KEYS = [
    'case', 'status', 'simulated_time', 'steps', 'particles', 'fluid_particles', 'wall_time_s',
    'real_time_factor', 'particle_steps_per_s', 'ppe_iterations_mean', 'ppe_iterations_max',
    'ppe_residual_max', 'warnings', 'final', 'config',
]
PNG_MAGIC = b'\x89PNG\r\n\x1a\n'


def _cli(*args, timeout=600):
    return subprocess.run([*CLI, *args], cwd=ROOT, env=os.environ.copy(), capture_output=True,
                          text=True, timeout=timeout)


def _assert_png(path):
    assert os.path.isfile(path), path
    assert os.path.getsize(path) > 1024, path
    with open(path, 'rb') as f:
        assert f.read(8) == PNG_MAGIC, path


@pytest.mark.parametrize('command', [[], ['run'], ['bench'], ['params'], ['config']])
def test_help_exits_0(command):
    proc = _cli(*command, '--help', timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert 'usage: isph-twin' in proc.stdout


def test_run_help_names_the_default_config():
    proc = _cli('run', '--help', timeout=120)
    assert 'config/CASE.yaml' in proc.stdout


def test_help_does_not_import_numba():
    probe = ('import sys; from isph_twin import cli; cli.build_parser(); '
             'print(sorted(m for m in ("numba", "scipy", "matplotlib", "isph_twin.core") '
             'if m in sys.modules))')
    proc = subprocess.run([sys.executable, '-c', probe], cwd=ROOT, env=os.environ.copy(),
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == '[]'


def test_main_returns_codes_in_process(capsys):
    assert cli.main(['--help']) == 0
    assert cli.main(['no-such-command']) == 2
    assert cli.main([]) == 2
    capsys.readouterr()


def test_case_names_match_the_registry():
    from isph_twin import cases
    assert set(cli.CASE_NAMES) == set(cases.CASES)


@pytest.fixture(scope='module')
def hydrostatic_run(tmp_path_factory):
    out = tmp_path_factory.mktemp('hydrostatic')
    proc = _cli('run', 'hydrostatic', *SMALL_TANK, '--duration', '0.05', '--out', str(out))
    return proc, out


def test_run_hydrostatic_exits_0(hydrostatic_run):
    proc, out = hydrostatic_run
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert 'Traceback' not in proc.stderr
    assert 'config/hydrostatic.yaml' in proc.stderr       # the shipped config is the default
    assert str(out) in proc.stdout
    assert 'real-time factor' in proc.stdout


def test_run_hydrostatic_summary(hydrostatic_run):
    _, out = hydrostatic_run
    with open(out / 'summary.json') as f:
        s = json.load(f)
    missing = [k for k in SUMMARY_KEYS if k not in s]
    assert not missing, missing
    assert s['case'] == 'hydrostatic'
    assert s['status'] == 'ok'
    assert s['simulated_time'] >= 0.05
    assert s['steps'] > 0
    assert s['particles'] > s['fluid_particles'] > 0
    assert s['real_time_factor'] > 0
    assert s['particle_steps_per_s'] > 0
    assert set(s['final']) >= {'max_speed', 'pressure_error_max'}
    assert s['warnings']['count'] >= 0
    cfg = s['config']
    assert cfg['case'] == 'hydrostatic'
    assert cfg['duration'] == 0.05
    assert cfg['solver.dx'] == 0.025
    assert set(cfg) == set(params.PARAMS)


def test_run_hydrostatic_series_and_config(hydrostatic_run):
    _, out = hydrostatic_run
    with open(out / 'series.csv', newline='') as f:
        rows = list(csv.DictReader(f))
    assert len(rows) >= 2
    assert {'t', 'step', 'dt', 'ppe_iterations', 'ppe_residual', 'wall_s', 'max_speed',
            'pressure_error_max'} <= set(rows[0])
    assert float(rows[0]['t']) == 0.0
    assert float(rows[-1]['t']) >= 0.05
    cfg = params.load_config(str(out / 'config.yaml'))
    with open(out / 'summary.json') as f:
        assert cfg == json.load(f)['config']


def test_run_hydrostatic_plots(hydrostatic_run):
    _, out = hydrostatic_run
    _assert_png(out / 'particles.png')
    _assert_png(out / 'series.png')


def _bad_config(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    return str(path)


BAD_INPUTS = {
    'unknown case': lambda tmp: ['run', 'no_such_case'],
    'negative alpha': lambda tmp: ['run', 'hydrostatic', '--set', 'solver.alpha=-1'],
    'unknown parameter': lambda tmp: ['run', 'hydrostatic', '--set', 'no.such=1'],
    'set without =': lambda tmp: ['run', 'hydrostatic', '--set', 'solver.dx'],
    'bad choice': lambda tmp: ['run', 'hydrostatic', '--set', 'solver.amg=magic'],
    'negative duration': lambda tmp: ['run', 'hydrostatic', '--duration', '-1'],
    'typo in config': lambda tmp: ['run', 'hydrostatic', '--config', _bad_config(
        tmp, 'typo.yaml', 'isph_twin:\n  ros__parameters:\n    solver:\n      dxx: 0.01\n')],
    'config not yaml': lambda tmp: ['run', 'hydrostatic', '--config', _bad_config(
        tmp, 'bad.yaml', 'isph_twin: ros__parameters: [\n  - {{ nope\n')],
    'config wrong layout': lambda tmp: ['run', 'hydrostatic', '--config', _bad_config(
        tmp, 'flat.yaml', 'solver:\n  dx: 0.01\n')],
    'missing config': lambda tmp: ['run', 'hydrostatic', '--config',
                                   str(tmp / 'does_not_exist.yaml')],
    'config for unknown case': lambda tmp: ['config', 'no_such_case'],
    'bench zero steps': lambda tmp: ['bench', '--steps', '0'],
}


@pytest.mark.parametrize('what', sorted(BAD_INPUTS))
def test_bad_input_exits_2_with_one_line(what, tmp_path):
    args = BAD_INPUTS[what](tmp_path)
    if args[0] == 'run':
        args += ['--out', str(tmp_path / 'out')]
    proc = _cli(*args, timeout=120)
    assert proc.returncode == 2, (proc.returncode, proc.stdout, proc.stderr)
    assert 'Traceback' not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert 'error' in lines[0]
    assert not (tmp_path / 'out' / 'summary.json').exists()


@pytest.mark.parametrize('item, value', [
    ('solver.body_force_x=1e-4', 1e-4),          # YAML 1.1 reads 1e-4 as a string
    ('solver.dx=0.005', 0.005),
    ('solver.ppe_maxiter=50', 50),
    ('solver.clamp_negative_pressure=false', False),
    ('solver.amg=jacobi', 'jacobi'),
    ('duration=2', 2.0),
])
def test_set_values_are_yaml_scalars(item, value):
    name, parsed = cli.parse_set(item)
    assert name == item.split('=')[0]
    assert parsed == value
    assert type(parsed) is type(value)


def test_params_markdown_lists_every_parameter():
    proc = _cli('params', '--markdown', timeout=120)
    assert proc.returncode == 0, proc.stderr
    rows = [line for line in proc.stdout.splitlines() if line.startswith('| `')]
    names = [row.split('`')[1] for row in rows]
    assert names == list(params.PARAMS)


def test_params_text_lists_every_parameter(capsys):
    assert cli.main(['params']) == 0
    text = capsys.readouterr().out
    for name in params.PARAMS:
        assert f'\n{name} [' in '\n' + text


@pytest.mark.parametrize('case', cli.CASE_NAMES)
def test_config_command_writes_complete_defaults(case, tmp_path):
    path = tmp_path / f'{case}.yaml'
    assert cli.main(['config', case, '-o', str(path)]) == 0
    expected = params.defaults()
    expected['case'] = case
    assert params.load_config(str(path)) == expected


def test_diverged_run_exits_1_with_summary(tmp_path, monkeypatch, capsys):
    from isph_twin import cases
    from isph_twin.core.solver import SimulationDiverged
    real_build = cases.build

    def build(name, cfg):
        case = real_build(name, cfg)
        step = case.model.step

        def failing_step(dt=None):
            if case.model.state.step >= 3:
                raise SimulationDiverged('test: velocity blew up')
            return step(dt)

        case.model.step = failing_step
        return case

    monkeypatch.setattr(cases, 'build', build)
    rc = cli.main(['run', 'hydrostatic', *SMALL_TANK, '--duration', '0.05', '--no-progress',
                   '--out', str(tmp_path)])
    err = capsys.readouterr().err
    assert rc == 1
    assert 'velocity blew up' in err
    assert 'Traceback' not in err
    with open(tmp_path / 'summary.json') as f:
        s = json.load(f)
    assert s['status'] == 'diverged'
    assert 'velocity blew up' in s['message']
    assert s['steps'] == 3
    assert (tmp_path / 'series.csv').is_file()
    _assert_png(tmp_path / 'particles.png')


def test_bench_json_small():
    proc = _cli('bench', '--json', '--particles', '1500', '--steps', '2', '--warmup', '1')
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    assert {'date', 'machine', 'results'} <= set(doc)
    assert {'cpu', 'nproc', 'numba_threads', 'numba_threading_layer', 'python', 'numpy',
            'numba', 'scipy', 'pyamg'} <= set(doc['machine'])
    (r,) = doc['results']
    assert r['status'] == 'ok'
    assert abs(r['particles'] - 1500) < 0.1 * 1500
    assert r['steps'] == 2
    for key in ('fluid_particles', 'wall_s', 'particle_steps_per_s', 'ms_per_step',
                'mean_ppe_iterations', 'amg_setups', 'real_time_factor'):
        assert key in r, key
    assert set(r['split_ms_per_step']) == {'neighbours', 'assembly', 'solve', 'rest'}


def test_bench_case_json_twin_config():
    cfg = os.path.join(ROOT, 'config', 'seawall_overflow_twin.yaml')
    proc = _cli('bench', '--json', '--case', cfg, '--steps', '3', '--repeats', '2',
                '--warmup-time', '0.5')
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    assert doc['case'] == 'seawall_overflow' and doc['repeats'] == 2
    (r,) = doc['results']
    assert r['status'] == 'ok'
    assert r['steps'] == 3 and len(r['ms_per_step_repeats']) == 2
    assert r['particles'] > 1000 and r['T_start'] >= 0.5
    assert set(r['split_ms_per_step']) == {'neighbours', 'assembly', 'solve', 'rest', 'bed',
                                           'twin'}
    assert min(r['ms_per_step_repeats']) <= r['ms_per_step'] <= max(r['ms_per_step_repeats'])


def test_bench_case_missing_config_is_one_line_error(tmp_path):
    proc = _cli('bench', '--case', str(tmp_path / 'none.yaml'))
    assert proc.returncode != 0
    assert 'no configuration file' in proc.stderr
