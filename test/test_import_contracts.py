"""The rings' import contracts (.importlinter, checked with import-linter): each ring imports
only from the rings below it (cli > ensemble > ros > offline > io > twin > cases > core >
params), the model rings import no ROS, MCAP, Rerun or Dask module, and offline runs never need
the node or Dask.
Extends test_core_purity.py, which checks the modules core actually loads at run time."""

import configparser
import os
import pkgutil
import subprocess
import sys

import isph_twin

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONFIG = os.path.join(ROOT, '.importlinter')
LINT = os.path.join(os.path.dirname(sys.executable), 'lint-imports')


def _lint(config):
    return subprocess.run([LINT, '--config', config, '--no-cache'], cwd=ROOT,
                          env=os.environ.copy(), capture_output=True, text=True, timeout=300)


def test_contracts_hold():
    proc = _lint(CONFIG)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-2000:]
    assert 'Contracts: 3 kept, 0 broken.' in proc.stdout


def test_every_module_has_a_ring():
    """A new top-level module or subpackage must be placed in the layers (or the contract
    would not look at it)."""
    cfg = configparser.ConfigParser()
    cfg.read(CONFIG)
    layers = {s.strip() for s in cfg['importlinter:contract:rings']['layers'].split('\n')
              if s.strip()}
    tops = {f'isph_twin.{m.name}' for m in pkgutil.iter_modules(isph_twin.__path__)}
    assert tops == layers, (sorted(tops - layers), sorted(layers - tops))


def test_a_reversed_ring_is_reported(tmp_path):
    """The contract sees the real imports: with the rings upside down it breaks."""
    cfg = configparser.ConfigParser()
    cfg.read(CONFIG)
    sec = cfg['importlinter:contract:rings']
    sec['layers'] = '\n' + '\n'.join(reversed([s for s in sec['layers'].split('\n') if s]))
    for name in list(cfg.sections()):
        if name.startswith('importlinter:contract:') and name != 'importlinter:contract:rings':
            cfg.remove_section(name)
    path = tmp_path / 'reversed.ini'
    with open(path, 'w') as f:
        cfg.write(f)
    proc = _lint(str(path))
    assert proc.returncode != 0
    assert 'BROKEN' in proc.stdout and 'isph_twin.cli' in proc.stdout
