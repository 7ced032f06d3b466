"""params.load_config on hand-written files: exponent floats without a dot (as ROS 2 reads them),
range checks and unknown names, each rejected with a message naming the parameter."""

import pytest

from isph_twin import params


def _write(tmp_path, body):
    path = tmp_path / 'cfg.yaml'
    path.write_text('isph_twin:\n  ros__parameters:\n' + body, encoding='utf-8')
    return str(path)


@pytest.mark.parametrize('text, value', [('1e-4', 1e-4), ('1.0e-4', 1e-4), ('-2E1', -20.0),
                                         ('+1.5e+1', 15.0), ('3e0', 3.0)])
def test_exponent_without_dot_is_a_float(tmp_path, text, value):
    """solver.body_force_x written as 1e-4 (YAML 1.1 would make it a string) loads as the float
    1e-4 (exact), like the dotted spellings; other values keep their defaults."""
    cfg = params.load_config(_write(tmp_path, f'    solver:\n      body_force_x: {text}\n'))
    assert type(cfg['solver.body_force_x']) is float
    assert cfg['solver.body_force_x'] == value
    assert cfg['solver.ppe_maxiter'] == params.PARAMS['solver.ppe_maxiter'].default


def test_integers_stay_integers(tmp_path):
    """2 stays an int, so an integer parameter loads as int."""
    cfg = params.load_config(_write(tmp_path, '    solver:\n      ppe_maxiter: 2\n'))
    assert type(cfg['solver.ppe_maxiter']) is int and cfg['solver.ppe_maxiter'] == 2


@pytest.mark.parametrize('body, name, reason', [
    ('    solver:\n      body_force_x: 1e3\n', 'solver.body_force_x', 'above the maximum'),
    ('    solver:\n      dx: 0.0\n', 'solver.dx', 'below the minimum'),
    ('    solver:\n      alpha: -1e-2\n', 'solver.alpha', 'below the minimum'),
    ("    solver:\n      body_force_x: '1e-4'\n", 'solver.body_force_x', 'expected a number'),
    ('    solver:\n      amg: multigrid\n', 'solver.amg', 'is not one of'),
    ('    solver:\n      alfa: 0.01\n', 'solver.alfa', 'unknown parameter'),
    ('    dam_brake:\n      width: 0.1\n', 'dam_brake.width', 'unknown parameter'),
    ('    pipeline:\n      onset_rows: 3\n', 'pipeline.onset_rows',
     'was replaced by pipeline.onset_depth'),
])
def test_bad_values_are_rejected_with_the_name(tmp_path, body, name, reason):
    """Out-of-range values, a quoted number, a bad choice and unknown names raise ValueError
    whose message names the file, the parameter and the reason."""
    path = _write(tmp_path, body)
    with pytest.raises(ValueError) as err:
        params.load_config(path)
    msg = str(err.value)
    assert path in msg and name in msg and reason in msg


def test_model_config_sections_are_typed_validated_and_read_only():
    """params.model_config: the core's parameters as attributes of three sections, declared
    defaults where the flat config lacks a key, validation as everywhere, unknown names and
    writes refused."""
    cfg = params.model_config({'solver.dx': 0.02, 'sand.porosity': 0.35})
    assert cfg.solver.dx == 0.02 and cfg.sand.porosity == 0.35
    assert cfg.solver.h_factor == params.PARAMS['solver.h_factor'].default
    assert cfg.porous.gamma_p == params.PARAMS['porous.gamma_p'].default
    with pytest.raises(AttributeError, match='solver.dz is not a declared parameter'):
        cfg.solver.dz
    with pytest.raises(AttributeError, match='read-only'):
        cfg.solver.dx = 1.0
    with pytest.raises(ValueError, match='solver.dx'):
        params.model_config({'solver.dx': -1.0})
    declared = {n for n in params.PARAMS if n.startswith(('solver.', 'porous.', 'sand.'))}
    seen = {f'{s}.{k}' for s in ('solver', 'porous', 'sand')
            for k in getattr(cfg, s)._values}
    assert seen == declared
    import copy
    assert copy.deepcopy(cfg) == cfg
