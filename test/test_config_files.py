"""The shipped config/*.yaml: each loads with params.load_config (declared names, valid values),
names a known case explicitly, is called CASE.yaml (the file `isph-twin run CASE` picks by
default) or CASE_VARIANT.yaml (e.g. vertical_jet_twin.yaml), and writes floats as floats
(ROS 2 parameters are typed: 2 is an integer, not a double). twin_node*.yaml are node
configurations of a scour case. config/ensemble_*.yaml are ensemble specs, not parameter files
(checked by test_ensemble.py)."""

import glob
import os

import pytest
import yaml

from isph_twin import cases
from isph_twin import cli
from isph_twin import params

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONFIGS = sorted(p for p in glob.glob(os.path.join(ROOT, 'config', '*.yaml'))
                 if not os.path.basename(p).startswith('ensemble_'))
DEFAULTS = [p for p in CONFIGS if os.path.splitext(os.path.basename(p))[0] in cases.CASES]


def _raw(path):
    with open(path, encoding='utf-8') as f:
        doc = yaml.safe_load(f)
    return params.flatten(doc[params.NODE_NAME]['ros__parameters'])


def test_there_are_config_files():
    assert CONFIGS, 'no config/*.yaml'


def test_every_case_has_a_config_file():
    names = {os.path.splitext(os.path.basename(p))[0] for p in CONFIGS}
    assert set(cases.CASES) <= names


@pytest.mark.parametrize('path', CONFIGS, ids=os.path.basename)
def test_config_loads_and_names_a_known_case(path):
    cfg = params.load_config(path)
    raw = _raw(path)
    assert 'case' in raw, f'{path} does not set case'
    assert cfg['case'] in cases.CASES
    base = os.path.basename(path)
    assert (base == cfg['case'] + '.yaml' or base.startswith(cfg['case'] + '_')
            or (base.startswith('twin_node') and cfg['case'] in ('vertical_jet',
                                                                 'seawall_overflow'))), base
    assert {'duration', 'output_interval'} <= set(raw)


@pytest.mark.parametrize('path', CONFIGS, ids=os.path.basename)
def test_config_values_have_the_declared_types(path):
    for name, value in _raw(path).items():
        declared = params.PARAMS[name].type
        assert type(value) is declared, (
            f'{os.path.basename(path)}: {name} = {value!r} is {type(value).__name__}, '
            f'declared {declared.__name__} (write 2.0, not 2; 1.0e-4, not 1e-4)')


@pytest.mark.parametrize('path', DEFAULTS, ids=os.path.basename)
def test_run_uses_the_shipped_config_by_default(path):
    case = os.path.splitext(os.path.basename(path))[0]
    assert os.path.samefile(cli.default_config_path(case), path)
