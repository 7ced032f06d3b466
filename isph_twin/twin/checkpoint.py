"""Checkpoints of a :class:`isph_twin.twin.twin.Twin` on disk: save, load, resume.

One checkpoint is one ``.npz`` file (numpy's zip of arrays, read with ``allow_pickle=False``),
written atomically (a temporary file in the same folder, fsync, ``os.replace``), holding
everything that evolves:

- the particle state (every :attr:`State.FIELDS` array, in the current order) and its t, step;
- the inlet (its scalars and arrays), the bed (pick-up accumulators, averaged exit gradients,
  its scalars: exported grains, velocity ratios; its counts), the case's scalars (input
  values, removed water, idle time), the model's counters, the twin's step counters;
- the pressure solver's multigrid hierarchy (``rs_numba``) with its age, so that a resumed run
  repeats the uninterrupted one bit for bit (the hierarchy otherwise is rebuilt at the first
  step after a restore, which re-sorts the particles and changes the round-off);
- the member ``meta`` (UTF-8 JSON text as a uint8 array): format, version, the run
  configuration, t, step, particle count and whether the resume is exact.

    from isph_twin.twin import checkpoint
    checkpoint.save(tw, 'ckpt.npz', 'run')                # -> run/ckpt.npz (inside run/ only)
    tw2 = checkpoint.load('run/ckpt.npz')                 # a new Twin, same configuration
    checkpoint.restore_into(tw, 'run/ckpt.npz')           # into an existing Twin
    ck = checkpoint.Checkpointer(tw, 'run', every_s=60.0, keep=3)
    ck.maybe_save()                                       # after each step; ck.save() at exit

Writes are confined to the configured folder: a path with a ``..`` component, or one that
resolves (symlinks followed) outside the folder, is refused with :class:`CheckpointError`.
A file that is not a readable checkpoint of this format also gives :class:`CheckpointError`
(naming the file), never another exception.
"""

import io
import json
import math
import os
import re
import time
import zipfile

import numpy as np

from isph_twin import __version__
from isph_twin.core import sph
from isph_twin.core.ppe import PressureSolver
from isph_twin.core.solver import State
from isph_twin.core.statedict import plain
from isph_twin.core.statedict import SCALARS

FORMAT = 'isph_twin.twin.checkpoint'
VERSION = 1
SUFFIX = '.npz'
_META = 'meta (JSON)'                # how messages name it
_META_KEY = 'meta'                   # the npz member meta.npy: JSON bytes (uint8)
# Configuration keys that define the model; a checkpoint goes only into a twin that agrees on
# these (node.*, rerun.*, record.*, duration and output_interval may differ).
_MODEL_PREFIXES = ('case', 'solver.', 'porous.', 'sand.', 'vertical_jet.', 'seawall.',
                   'idle_', 'dam_break.', 'hydrostatic.', 'poiseuille.', 'seepage.',
                   'taylor_green.')
_KINDS = ('FLUID', 'WALL', 'SAND', 'SUSPENDED', 'ROCK', 'INLET')     # isph_twin.core.sph


class CheckpointError(ValueError):
    """A checkpoint cannot be written or read as asked; the message names the file."""


# ----------------------------------------------------------------------------- paths
def confine(base_dir, path):
    """The real path of ``path`` (relative paths are taken inside ``base_dir``) if it lies
    inside ``base_dir`` after resolving symlinks; CheckpointError for a ``..`` component, a
    path outside the folder or a name not ending in ``.npz``."""
    if base_dir is None or os.fspath(base_dir) == '':
        raise CheckpointError('no checkpoint folder configured')
    p = os.fspath(path)
    if not p:
        raise CheckpointError('empty checkpoint path')
    if '..' in re.split(r'[\\/]+', p):
        raise CheckpointError(f'checkpoint path {p!r} contains ".."')
    root = os.path.realpath(os.fspath(base_dir))
    full = p if os.path.isabs(p) else os.path.join(root, p)
    real = os.path.realpath(full)
    if not real.startswith(root + os.sep):
        raise CheckpointError(f'checkpoint path {p} resolves to {real}, outside the checkpoint '
                              f'folder {root}')
    if not real.endswith(SUFFIX):
        raise CheckpointError(f'checkpoint path {p} must end in {SUFFIX}')
    return real


def _model_keys(cfg):
    return {k: v for k, v in cfg.items() if k.startswith(_MODEL_PREFIXES)}


# ----------------------------------------------------------------------------- capture
def _hierarchy(ppe_state, arrays):
    """The hierarchy of a PressureSolver.state_dict into ``arrays`` (the npz names of format
    version 1); its description for the metadata, or None when there is none."""
    hier = ppe_state['hierarchy']
    if hier is None:
        return None
    for name, a in hier['arrays'].items():
        arrays[f'ppe.{name}'] = a
    for name, pack in hier['packs'].items():
        for k, a in enumerate(pack):
            arrays[f'ppe.{name}.{k}'] = a
    return {'nlev': hier['nlev'], 'omega': hier['omega'], 'nu': hier['nu'],
            'packs': len(hier['packs']['c_pack'])}


def capture(twin):
    """(meta dict, {name: array}) of everything that evolves in ``twin``: its state protocol's
    tree (:meth:`Twin.state_dict` with the PPE hierarchy) laid out as format version 1 (scalars
    in the metadata, arrays as npz members)."""
    tree = twin.state_dict(with_ppe=True)
    case = tree['case']
    model = case['model']
    arrays = {f'state.{name}': np.ascontiguousarray(a) for name, a in model['state'].items()}
    arrays['bed.pick'] = np.ascontiguousarray(case['bed']['pick'])
    arrays['bed.exit_gradient'] = np.ascontiguousarray(case['bed']['exit_gradient'])
    for k, v in case['inlet']['arrays'].items():
        arrays[f'inlet.{k}'] = v
    ppe = model['ppe']
    hier = _hierarchy(ppe, arrays)
    exact = hier is not None or twin.case.model.ppe.needs_rebuild
    meta = {
        'format': FORMAT, 'version': VERSION, 'isph_twin': __version__,
        'case': twin.cfg['case'], 't': model['t'], 'step': model['step'],
        'n_particles': int(len(model['state']['pos'])), 'config': dict(twin.cfg),
        'twin': {'steps': tree['steps'], 'idle_steps': tree['idle_steps']},
        'case_scalars': case['scalars'],
        'inlet_class': case['inlet']['class'], 'inlet': case['inlet']['scalars'],
        'bed': {'scalars': case['bed']['scalars'],
                'counts': {k: int(v) for k, v in case['bed']['counts'].items()}},
        'model': {'bed_guarded': model['bed_guarded']},
        'ppe': {'method': ppe['method'], 'age': ppe['age'], 'iters_fresh': ppe['iters_fresh'],
                'setups': ppe['setups'], 'hierarchy': hier},
        'exact_resume': bool(exact),
    }
    return meta, arrays


# ----------------------------------------------------------------------------- save
def _fsync_dir(path):
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def write_atomic(path, meta, arrays):
    """Write the checkpoint file ``path`` (already confined) atomically."""
    folder = os.path.dirname(path)
    if not os.path.isdir(folder):
        raise CheckpointError(f'{path}: folder {folder} does not exist')
    tmp = os.path.join(folder, f'.{os.path.basename(path)}.tmp-{os.getpid()}')
    data = dict(arrays)
    text = json.dumps(meta, sort_keys=True).encode('utf-8')
    data[_META_KEY] = np.frombuffer(text, dtype=np.uint8)
    try:
        with open(tmp, 'xb') as f:
            np.savez(f, **data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as e:
        try:
            os.remove(tmp)
        except OSError:
            pass
        raise CheckpointError(f'{path}: cannot write: {e.strerror or e}') from None
    _fsync_dir(folder)
    return path


def save(twin, path, base_dir):
    """Save ``twin`` to ``path`` (inside ``base_dir``; relative paths are taken there) and
    return the real path. The folder ``base_dir`` is created if missing."""
    if base_dir is None or os.fspath(base_dir) == '':
        raise CheckpointError('no checkpoint folder configured')
    try:
        os.makedirs(os.path.realpath(os.fspath(base_dir)), exist_ok=True)
    except OSError as e:
        raise CheckpointError(f'cannot create checkpoint folder {base_dir}: {e.strerror}') \
            from None
    real = confine(base_dir, path)
    meta, arrays = capture(twin)
    if not (np.isfinite(arrays['state.pos']).all() and np.isfinite(arrays['state.vel']).all()
            and np.isfinite(arrays['state.p']).all()):
        raise CheckpointError(f'{real}: the state is not finite; not saved')
    return write_atomic(real, meta, arrays)


# ----------------------------------------------------------------------------- read
def _read(path):
    """(meta, {name: array}) from a checkpoint file; CheckpointError for anything else."""
    p = os.fspath(path)
    try:
        with open(p, 'rb') as f:
            raw = f.read()
    except OSError as e:
        raise CheckpointError(f'{p}: cannot read: {e.strerror}') from None
    try:
        # every member's CRC first: np.load reads only as many bytes as an array's header
        # asks for, so it does not reach the end of a member, where zipfile checks the CRC (a
        # flipped bit in a header's byte order or Fortran flag loaded silently otherwise)
        with zipfile.ZipFile(io.BytesIO(raw)) as zf:
            bad = zf.testzip()
        if bad is not None:
            raise CheckpointError(f'{p}: member {bad} fails its CRC (corrupt)')
        with np.load(io.BytesIO(raw), allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except CheckpointError:
        raise
    except Exception as e:          # zipfile, zlib, numpy header errors: all mean "corrupt"
        raise CheckpointError(f'{p}: not a readable checkpoint ({type(e).__name__}: {e})') \
            from None
    blob = arrays.pop(_META_KEY, None)
    if blob is None or blob.dtype != np.uint8 or blob.ndim != 1:
        raise CheckpointError(f'{p}: no {_META} member (not an isph_twin checkpoint)')
    try:
        meta = json.loads(blob.tobytes().decode('utf-8'))
    except (UnicodeDecodeError, ValueError) as e:
        raise CheckpointError(f'{p}: {_META} is not valid JSON ({e})') from None
    if not isinstance(meta, dict) or meta.get('format') != FORMAT:
        raise CheckpointError(f'{p}: not an isph_twin checkpoint (format '
                              f'{meta.get("format") if isinstance(meta, dict) else None!r})')
    if meta.get('version') != VERSION:
        raise CheckpointError(f'{p}: checkpoint version {meta.get("version")!r}; this isph_twin '
                              f'reads version {VERSION}')
    return meta, arrays


def read_metadata(path):
    """The metadata of a checkpoint (format, version, config, t, step, ...), a dict."""
    return _read(path)[0]


def _need(meta, path, *keys, types=dict):
    node = meta
    for k in keys:
        if not isinstance(node, dict) or k not in node:
            raise CheckpointError(f'{path}: {".".join(keys)} missing from {_META}')
        node = node[k]
    if not isinstance(node, types):
        raise CheckpointError(f'{path}: {".".join(keys)} has the wrong type in {_META}')
    return node


def _state_from(meta, arrays, path):
    n = _need(meta, path, 'n_particles', types=int)
    fields = {}
    for name in State.FIELDS:
        a = arrays.get(f'state.{name}')
        if a is None:
            raise CheckpointError(f'{path}: array state.{name} missing')
        shape, dtype = State.shape(name, n), np.dtype(State.LAYOUT[name][1])
        if a.shape != shape or a.dtype != dtype:
            raise CheckpointError(f'{path}: state.{name} has shape {a.shape} and type '
                                  f'{a.dtype}, expected {shape} {dtype}')
        fields[name] = np.array(a, copy=True)
    if not all(np.isfinite(fields[k]).all() for k in ('pos', 'vel', 'p', 'mass', 'eps')):
        raise CheckpointError(f'{path}: the particle state is not finite')
    known = np.array([getattr(sph, k) for k in _KINDS if hasattr(sph, k)], np.int8)
    if not np.isin(fields['kind'], known).all():
        raise CheckpointError(f'{path}: unknown particle kinds in state.kind')
    t = _need(meta, path, 't', types=(int, float))
    step = _need(meta, path, 'step', types=int)
    if not math.isfinite(t):
        raise CheckpointError(f'{path}: t is not finite')
    st = State(fields['pos'], fields['vel'], fields['kind'], fields['mass'], p=fields['p'],
               rho=fields['rho'], eps=fields['eps'], ids=fields['ids'], normal=fields['normal'],
               t=float(t), step=int(step))
    return st


def _checked_scalars(obj, values, path, what):
    """``values`` (a dict from the file) checked against the attributes of ``obj``: the same
    names, scalars of the same type (an int where a float is kept is taken as a float)."""
    if not isinstance(values, dict):
        raise CheckpointError(f'{path}: {what} is not a mapping')
    have = vars(obj)
    out = {}
    for k, v in values.items():
        if k not in have:
            raise CheckpointError(f'{path}: {what} has no attribute {k!r} here')
        old = plain(have[k])
        if not isinstance(v, SCALARS):
            raise CheckpointError(f'{path}: {what}.{k} is not a scalar')
        if isinstance(old, float) and isinstance(v, int) and not isinstance(v, bool):
            v = float(v)
        if old is not None and v is not None and type(old) is not type(v):
            raise CheckpointError(f'{path}: {what}.{k} is a {type(v).__name__}, expected '
                                  f'{type(old).__name__}')
        out[k] = v
    return out


def _int(meta, path, *keys, default=None, none=False):
    node = meta
    for k in keys:
        node = node.get(k, default) if isinstance(node, dict) else default
    if node is None and none:
        return None
    if isinstance(node, bool) or not isinstance(node, int):
        raise CheckpointError(f'{path}: {".".join(keys)} is not an integer')
    return node


def _hierarchy_from(meta, arrays, n, path):
    """The stored rs_numba hierarchy (PressureSolver.hierarchy_from), checked against the state
    size; None if none stored."""
    from isph_twin.core.ppe import PressureSolver
    info = meta['ppe'].get('hierarchy')
    if not info:
        return None
    try:
        packs = int(info['packs'])
        state = {'hierarchy': {
            'nlev': info['nlev'], 'omega': info['omega'], 'nu': info['nu'],
            'arrays': {k: arrays[f'ppe.{k}'] for k in PressureSolver.HIERARCHY_ARRAYS},
            'packs': {k: tuple(arrays[f'ppe.{k}.{j}'] for j in range(packs))
                      for k in PressureSolver.HIERARCHY_PACKS}}}
        return PressureSolver.hierarchy_from(state, n)
    except KeyError as e:
        raise CheckpointError(f'{path}: the stored multigrid hierarchy is incomplete '
                              f'({e})') from None
    except (TypeError, ValueError) as e:
        raise CheckpointError(f'{path}: the stored {e}') from None


def restore_into(twin, path, check_config=True):
    """Put the checkpoint ``path`` into ``twin`` (built from the same model configuration:
    CheckpointError names the keys that differ, unless ``check_config`` is False). Returns
    the checkpoint's metadata. Everything is checked before anything is applied: when the
    file is refused, nothing in ``twin`` changes."""
    p = os.fspath(path)
    meta, arrays = _read(p)
    cfg = _need(meta, p, 'config')
    if check_config:
        mine, theirs = _model_keys(twin.cfg), _model_keys(cfg)
        diff = sorted(k for k in set(mine) | set(theirs) if mine.get(k) != theirs.get(k))
        if diff:
            raise CheckpointError(f'{p}: the checkpoint was made with another model '
                                  f'configuration (differs in {", ".join(diff[:8])}'
                                  f'{", ..." if len(diff) > 8 else ""})')
    c = twin.case
    m = c.model
    st = _state_from(meta, arrays, p)
    pick = arrays.get('bed.pick')
    if pick is None or pick.shape != c.bed.pick.shape or pick.dtype != np.float64 \
            or not np.isfinite(pick).all():
        raise CheckpointError(f'{p}: bed.pick is missing or does not fit this bed')
    # (checkpoints written before the piping criterion have none: it starts from zero)
    grad = arrays.get('bed.exit_gradient', np.zeros_like(c.bed.pick))
    if grad.shape != c.bed.pick.shape or grad.dtype != np.float64 or not np.isfinite(grad).all():
        raise CheckpointError(f'{p}: bed.exit_gradient does not fit this bed')
    inlet_class = type(c.inlet).__name__
    if _need(meta, p, 'inlet_class', types=str) != inlet_class:
        raise CheckpointError(f'{p}: the checkpoint has a {meta["inlet_class"]} inlet, this '
                              f'case a {inlet_class}')
    inlet_arrays = {k[len('inlet.'):]: v for k, v in arrays.items() if k.startswith('inlet.')}
    for k, v in inlet_arrays.items():
        old = getattr(c.inlet, k, None)
        if not isinstance(old, np.ndarray) or old.shape != v.shape or old.dtype != v.dtype:
            raise CheckpointError(f'{p}: inlet.{k} does not fit this inlet')
    inlet = _checked_scalars(c.inlet, _need(meta, p, 'inlet'), p, 'inlet')
    case = _checked_scalars(c, _need(meta, p, 'case_scalars'), p, 'case')
    counts = _need(meta, p, 'bed', 'counts')
    if set(counts) != set(c.bed.counts) or not all(
            isinstance(v, int) and not isinstance(v, bool) for v in counts.values()):
        raise CheckpointError(f'{p}: bed.counts has other entries than this bed')
    bed = _checked_scalars(c.bed, _need(meta, p, 'bed', 'scalars'), p, 'bed')
    steps = _int(meta, p, 'twin', 'steps')
    idle_steps = _int(meta, p, 'twin', 'idle_steps')
    bed_guarded = _int(meta, p, 'model', 'bed_guarded', default=0)
    _need(meta, p, 'ppe')
    ml = _hierarchy_from(meta, arrays, st.n, p) if m.ppe.method == 'rs_numba' else None
    if ml is not None:
        age = _int(meta, p, 'ppe', 'age')
        fresh = _int(meta, p, 'ppe', 'iters_fresh', none=True)
        setups = _int(meta, p, 'ppe', 'setups')
    # everything checked: apply, through the state protocol
    model = {'state': {name: getattr(st, name) for name in State.FIELDS}, 't': st.t,
             'step': st.step, 'bed_guarded': bed_guarded}
    if ml is not None:
        model['ppe'] = {'age': age, 'iters_fresh': fresh, 'setups': setups,
                        'hierarchy': PressureSolver.hierarchy_state(ml)}
    twin.load_state_dict({
        'case': {'scalars': case, 'model': model,
                 'inlet': {'class': inlet_class, 'scalars': inlet, 'arrays': inlet_arrays},
                 'bed': {'scalars': bed, 'counts': counts, 'pick': pick,
                         'exit_gradient': grad}},
        'steps': steps, 'idle_steps': idle_steps})
    return meta


def load(path, overrides=None):
    """A new Twin built from the checkpoint's configuration (``overrides``: non-model keys to
    change, e.g. node.* or record.*) with the checkpoint's state."""
    from isph_twin.twin.twin import Twin
    p = os.fspath(path)
    meta, _ = _read(p)
    cfg = dict(_need(meta, p, 'config'))
    if overrides:
        bad = sorted(k for k in overrides if k.startswith(_MODEL_PREFIXES))
        if bad:
            raise CheckpointError(f'{p}: model keys cannot be overridden on resume: '
                                  f'{", ".join(bad)}')
        cfg.update(overrides)
    try:
        tw = Twin(cfg)
    except ValueError as e:
        raise CheckpointError(f'{p}: the stored configuration does not build: {e}') from None
    restore_into(tw, p)
    return tw


# ----------------------------------------------------------------------------- periodic
def checkpoint_files(directory, prefix='checkpoint'):
    """Checkpoint files ``PREFIX_NNNNNN.npz`` in ``directory``, oldest first."""
    pat = re.compile(re.escape(prefix) + r'_(\d{6,})' + re.escape(SUFFIX) + '$')
    try:
        names = os.listdir(directory)
    except OSError:
        return []
    found = sorted((int(m.group(1)), n) for n in names for m in [pat.match(n)] if m)
    return [os.path.join(directory, n) for _, n in found]


def latest(directory, prefix='checkpoint'):
    """The newest checkpoint file in ``directory`` (None if there is none)."""
    files = checkpoint_files(directory, prefix)
    return files[-1] if files else None


class Checkpointer:
    """Periodic checkpoints of ``twin`` into ``directory``: :meth:`maybe_save` after each
    step writes ``PREFIX_NNNNNN.npz`` when ``every_s`` seconds of ``clock`` (wall time) have
    passed since the last one (every_s = 0: never on its own), :meth:`save` writes one now
    (shutdown). The newest ``keep`` files are kept; older ones of this prefix are removed
    (nothing else in the folder is touched). With a ``supervisor`` (isph_twin.twin.supervisor),
    periodic saves wait while it is not OK (no checkpoint of a reduced-step recovery).

    Counters: ``saved``, ``last_path``, ``last_cost_s`` (seconds the last save took),
    ``errors`` and ``last_error`` (a failed periodic save is counted, not raised)."""

    def __init__(self, twin, directory, every_s=60.0, keep=3, prefix='checkpoint',
                 clock=time.monotonic, supervisor=None):
        if not re.fullmatch(r'[A-Za-z0-9][A-Za-z0-9_-]*', prefix):
            raise CheckpointError(f'checkpoint prefix {prefix!r} must be a plain name')
        if not (every_s >= 0.0 and math.isfinite(every_s)) or int(keep) < 1:
            raise CheckpointError('every_s must be finite and >= 0, keep >= 1')
        if directory is None or os.fspath(directory) == '':
            raise CheckpointError('no checkpoint folder configured')
        self.twin = twin
        self.dir = os.path.realpath(os.fspath(directory))
        try:
            os.makedirs(self.dir, exist_ok=True)
        except OSError as e:
            raise CheckpointError(f'cannot create checkpoint folder {self.dir}: {e.strerror}') \
                from None
        self.every_s = float(every_s)
        self.keep = int(keep)
        self.prefix = prefix
        self.clock = clock
        self.supervisor = supervisor
        files = checkpoint_files(self.dir, prefix)
        self._seq = int(re.search(r'_(\d+)\.npz$', files[-1]).group(1)) + 1 if files else 0
        self._last = clock()
        self.saved = 0
        self.errors = 0
        self.last_error = None
        self.last_path = None
        self.last_cost_s = None
        self._clean_tmp()

    def _clean_tmp(self):
        pat = re.compile(r'^\.' + re.escape(self.prefix) + r'_\d{6,}\.npz\.tmp-\d+$')
        for n in os.listdir(self.dir):
            if pat.match(n):
                try:
                    os.remove(os.path.join(self.dir, n))
                except OSError:
                    pass

    def due(self):
        return self.every_s > 0.0 and self.clock() - self._last >= self.every_s

    def maybe_save(self):
        """Save if one is due (and the supervisor, if any, is OK); the path or None."""
        if not self.due():
            return None
        if self.supervisor is not None and self.supervisor.state != 'OK':
            return None
        try:
            return self.save()
        except CheckpointError as e:
            self.errors += 1
            self.last_error = str(e)
            self._last = self.clock()
            return None

    def save(self):
        """Write a checkpoint now; returns its path."""
        t0 = time.perf_counter()
        name = f'{self.prefix}_{self._seq:06d}{SUFFIX}'
        path = save(self.twin, name, self.dir)
        self._seq += 1
        self._last = self.clock()
        self.saved += 1
        self.last_path = path
        for old in checkpoint_files(self.dir, self.prefix)[:-self.keep]:
            try:
                os.remove(old)
            except OSError:
                pass
        self.last_cost_s = time.perf_counter() - t0
        return path

    def files(self):
        return checkpoint_files(self.dir, self.prefix)


__all__ = ['CheckpointError', 'Checkpointer', 'capture', 'checkpoint_files', 'confine',
           'latest', 'load', 'read_metadata', 'restore_into', 'save']
