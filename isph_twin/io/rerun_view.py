"""Rerun views of a run, live or recorded. The one module of isph_twin that imports ``rerun``.

:class:`RerunLogger` writes an ``.rrd`` file and/or streams to a running viewer. Every Rerun
call happens on one background thread that owns a dedicated ``rerun.RecordingStream`` (not the
global one, so several recordings can coexist in a process). The solver's side only throttles
(in simulated time), copies the arrays it needs and puts them into a bounded queue; when the
queue is full the frame is dropped and counted, so logging never stalls the solver.

Entity layout (constants below; the default blueprint is built from them):

- ``scene/particles/<kind>``: ``Points2D`` per particle kind (water, wall, bed_sand,
  suspended_sand, rock), radius dx/2, coloured by kind or by speed, pressure or hydraulic
  head P/(rho0 g) + z (the seepage through the sand).
- ``scene/bed/initial`` (static) and ``scene/bed/current``: bed profiles, ``LineStrips2D``.
- ``scene/geometry/<name>``: structure and nozzle outlines, static ``LineStrips2D``.
- ``series/<name>``: ``Scalars`` (scour_depth, water_level, inflow, seawall_fx,
  seawall_moment, exit_gradient, piping_safety_factor, real_time_factor, ppe_iterations,
  anything else given, e.g. probe_<k>); ``logger/dropped_frames``: frames dropped so far.

Timelines: ``sim_time`` (a duration, seconds of simulated time) and ``step`` (a sequence).

Rerun's 2-D views have y pointing down and cannot be told otherwise (rerun issue 1387), so the
scene is logged as (x, -z): the picture is upright, and a hovered point shows -z as its y.
:func:`read_recording` undoes the flip.
"""

import atexit
import collections
import ipaddress
import logging
import math
import os
import queue
import re
import threading
import urllib.parse
import warnings

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

log = logging.getLogger(__name__)

SIM_TIME = 'sim_time'
STEP = 'step'
SCENE = 'scene'
PARTICLES = 'scene/particles'
BED_INITIAL = 'scene/bed/initial'
BED_CURRENT = 'scene/bed/current'
GEOMETRY = 'scene/geometry'
SERIES = 'series'
DROPPED = 'logger/dropped_frames'

# particle kinds as in the message field ``kind`` (isph_twin.core.sph: FLUID 0, WALL 1, SAND 2,
# SUSPENDED 3, ROCK 4, INLET 5)
KIND_NAMES = {0: 'water', 1: 'wall', 2: 'bed_sand', 3: 'suspended_sand', 4: 'rock',
              5: 'inlet_feed'}
KIND_COLORS = {                     # RGB
    0: (40, 120, 230),              # water: blue
    1: (150, 150, 150),             # wall: grey
    2: (214, 184, 128),             # bed sand: tan
    3: (214, 110, 30),              # suspended sand: brown-orange
    4: (70, 70, 70),                # rock: dark grey
    5: (110, 170, 250),             # inlet feed: light blue
}
OTHER_KIND_COLOR = (230, 0, 200)
KIND_DRAW_ORDER = {1: 10.0, 4: 11.0, 2: 20.0, 0: 30.0, 5: 31.0, 3: 40.0}
# kinds that keep their kind colour when colouring by speed or pressure (fixed solids)
SOLID_KINDS = (1, 4)
COLOR_BY = ('kind', 'speed', 'pressure', 'head')

BED_INITIAL_COLOR = (235, 225, 190)
BED_CURRENT_COLOR = (200, 30, 30)
GEOMETRY_COLOR = (60, 60, 60)
NOZZLE_COLOR = (30, 160, 60)

# known series: name -> (legend label, colour); grouped into views by the blueprint
SERIES_STYLE = {
    'scour_depth': ('scour depth [m]', (200, 30, 30)),
    'water_level': ('water level [m]', (40, 120, 230)),
    'inflow': ('inflow', (20, 170, 170)),
    'seawall_fx': ('seawall force x [N/m]', (200, 90, 20)),
    'seawall_moment': ('seawall moment about the landward toe [N m/m]', (120, 80, 40)),
    'exit_gradient': ('exit gradient i_exit [-]', (30, 140, 60)),
    'piping_safety_factor': ('piping safety factor i_c/i_exit [-]', (160, 30, 120)),
    'real_time_factor': ('real-time factor [-]', (120, 60, 200)),
    'ppe_iterations': ('PPE iterations', (230, 140, 20)),
}
SERIES_VIEWS = (
    ('Scour depth', ('scour_depth',)),
    ('Water level and inflow', ('water_level', 'inflow')),
    ('Seawall load', ('seawall_fx', 'seawall_moment')),
    ('Seepage and piping', ('exit_gradient', 'piping_safety_factor')),
    ('Real-time factor', ('real_time_factor',)),
    ('PPE iterations', ('ppe_iterations',)),
)

# viridis at 0, 1/8, ..., 1 (matplotlib's table, rounded); interpolated to 256 entries
_VIRIDIS = np.array([(68, 1, 84), (71, 44, 122), (59, 81, 139), (44, 113, 142),
                     (33, 144, 141), (39, 173, 129), (92, 200, 99), (170, 220, 50),
                     (253, 231, 37)], float)
_LUT = np.stack([np.interp(np.linspace(0, 1, 256), np.linspace(0, 1, len(_VIRIDIS)),
                           _VIRIDIS[:, c]) for c in range(3)], axis=1).round().astype(np.uint8)

DEFAULT_URL = 'rerun+http://127.0.0.1:9876/proxy'
_URL_SCHEMES = ('rerun', 'rerun+http', 'rerun+https')
_STOP = object()
_SCALAR_BUFFER = 200000             # scalar samples held for the worker at most


def entity_name(name):
    """A name as one entity-path part: letters, digits and underscores."""
    out = re.sub(r'[^A-Za-z0-9_]+', '_', str(name)).strip('_')
    return out or 'unnamed'


def colormap(values, vmax, vmin=0.0):
    """Viridis RGB (N, 3) uint8 for ``values`` on [vmin, vmax]."""
    span = vmax - vmin
    if not span > 0.0:
        span = 1.0
    idx = np.clip((np.asarray(values, float) - vmin) * (255.0 / span), 0.0, 255.0)
    return _LUT[np.nan_to_num(idx).astype(np.intp)]


def check_url(url, allow_remote=False):
    """Return the viewer URL (default :data:`DEFAULT_URL` for '' or True); refuse a host that is
    not loopback unless ``allow_remote``. Raises ValueError with the reason."""
    if url is True or url in ('', None):
        return DEFAULT_URL
    parts = urllib.parse.urlsplit(str(url))
    if parts.scheme not in _URL_SCHEMES:
        raise ValueError(f'viewer URL {url!r}: scheme must be one of {", ".join(_URL_SCHEMES)} '
                         f'(e.g. {DEFAULT_URL})')
    host = parts.hostname
    if not host:
        raise ValueError(f'viewer URL {url!r} names no host')
    if not allow_remote and not _is_loopback(host):
        raise ValueError(f'viewer URL {url!r}: host {host!r} is not a loopback address; the '
                         'twin only streams to 127.0.0.1, ::1 or localhost unless remote '
                         'viewers are allowed explicitly')
    return str(url)


def _is_loopback(host):
    if host.lower() == 'localhost':
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _field(obj, name):
    if isinstance(obj, dict):
        return obj.get(name)
    return getattr(obj, name, None)


def _flip(xz):
    """[x, z] (float) -> Rerun 2-D [x, -z] as float32."""
    a = np.asarray(xz, dtype=np.float32)
    out = np.empty((a.shape[0], 2), np.float32)
    out[:, 0] = a[:, 0]
    out[:, 1] = -a[:, 1]
    return out


def default_blueprint(bounds=None, extra_series=True):
    """The default layout: the 2-D scene beside a column of time-series views.

    ``bounds`` (x0, x1, z0, z1) [m] fixes the scene's initial view; without it the viewer fits
    the data.
    """
    vb = None
    if bounds is not None:
        x0, x1, z0, z1 = (float(b) for b in bounds)
        vb = rrb.VisualBounds2D(x_range=[x0, x1], y_range=[-z1, -z0])
    scene = rrb.Spatial2DView(origin=SCENE, name='Scene (x right, z up)', visual_bounds=vb,
                              background=(255, 255, 255))
    views = [rrb.TimeSeriesView(origin=SERIES, name=title,
                                contents=[f'+ {SERIES}/{n}' for n in names])
             for title, names in SERIES_VIEWS]
    if extra_series:
        known = [n for _, names in SERIES_VIEWS for n in names]
        views.append(rrb.TimeSeriesView(
            origin='/', name='Other series and dropped frames',
            contents=[f'+ {SERIES}/**'] + [f'- {SERIES}/{n}' for n in known] +
            [f'+ {DROPPED}']))
    return rrb.Blueprint(
        rrb.Horizontal(scene, rrb.Vertical(*views), column_shares=[3, 2]),
        rrb.TimePanel(timeline=SIM_TIME),
        collapse_panels=False)


class RerunLogger:
    """Throttled, non-blocking Rerun logging of particle frames, bed profiles and series.

    ``path``: write an ``.rrd`` file; ``connect``: URL of a running viewer (``True`` or ''
    for :data:`DEFAULT_URL`); one of them is required, both is fine. Non-loopback viewer hosts
    are refused unless ``allow_remote``. ``fps``: particle frames per second of *simulated*
    time (0: every frame). ``scalar_fps``: the same for scalars sent outside frames (0: every
    call). ``dx``: particle spacing (point radius dx/2). ``color_by``: 'kind', 'speed',
    'pressure' (colour map on [0, speed_max] or [0, pressure_max]; a bound <= 0 takes each
    frame's maximum) or 'head' (P/rho_g + z on each frame's range: the seepage).
    ``queue_size``: frames waiting for the worker at most; a frame that finds the queue full
    is dropped and counted (``block=True`` waits instead: offline conversion). ``bounds``:
    (x0, x1, z0, z1) for the blueprint's initial scene view. ``rho_g``: rho0 g [Pa/m] of
    the head.

    Counters: ``logged`` (frames written), ``dropped`` (queue full), ``throttled`` (skipped by
    the frame rate), ``errors`` (frames the worker failed to log; ``last_error``).
    """

    def __init__(self, path=None, connect=None, fps=10.0, dx=0.01, color_by='kind',
                 app_id='isph_twin', queue_size=4, allow_remote=False, scalar_fps=0.0,
                 speed_max=0.0, pressure_max=0.0, bounds=None, block=False, recording_id=None,
                 name=None, close_timeout=10.0, rho_g=9810.0):
        if path is None and connect in (None, False):
            raise ValueError('RerunLogger needs a path (.rrd file) or a viewer URL (connect)')
        if color_by not in COLOR_BY:
            raise ValueError(f'color_by must be one of {COLOR_BY}, got {color_by!r}')
        if not (dx > 0 and math.isfinite(dx)):
            raise ValueError(f'dx must be positive, got {dx!r}')
        if int(queue_size) < 1:
            raise ValueError(f'queue_size must be >= 1, got {queue_size!r}')
        self.url = None if connect in (None, False) else check_url(connect, allow_remote)
        self.path = None if path is None else os.fspath(path)
        if self.path is not None:
            # fail here, in the caller, on a bad path; the worker opens the sink
            with open(self.path, 'wb'):
                pass
        self.fps = float(fps)
        self.scalar_fps = float(scalar_fps)
        self.dx = float(dx)
        self.color_by = color_by
        self.speed_max = float(speed_max)
        self.pressure_max = float(pressure_max)
        self.rho_g = float(rho_g)
        self.app_id = app_id
        self.block = bool(block)
        self.close_timeout = float(close_timeout)
        self.logged = 0
        self.dropped = 0
        self.throttled = 0
        self.errors = 0
        self.last_error = None
        self.scalars_dropped = 0
        self._frames = queue.Queue(maxsize=int(queue_size))
        self._control = collections.deque()            # static data: never dropped
        self._scalars = collections.deque()            # (t, step, name, value)
        self._lock = threading.Lock()                  # throttle state of the callers
        self._next_frame = None                        # sim time the next frame is due
        self._last_frame_t = None
        self._next_scalar = None
        self._last_scalar_t = None
        self._closed = False
        self._stop = threading.Event()
        self._ready = threading.Event()
        self._blueprint = default_blueprint(bounds)
        self._rec = None
        self._recording_id = recording_id
        self._name = name
        self._seen_kinds = set()
        self._bed0 = None
        self._styled = set()
        self._thread = threading.Thread(target=self._run, name='rerun-logger', daemon=True)
        self._thread.start()

        def _at_exit(ref=self):
            ref.close()
        self._atexit = _at_exit
        atexit.register(_at_exit)

    # ------------------------------------------------------------------ caller side
    @staticmethod
    def _due(t, nxt, last, fps):
        """(take, next due time) for a sample at sim time ``t`` on an fps grid."""
        if fps <= 0.0:
            return True, None
        period = 1.0 / fps
        tol = 1e-9 * max(1.0, abs(t))
        if nxt is None or last is None or t < last - tol:    # first sample, or time went back
            return True, t + period
        if t >= nxt - tol:
            k = math.floor((t - nxt + tol) / period) + 1      # skip the slots already passed
            return True, nxt + k * period
        return False, nxt

    def log_frame(self, sim_time, step, particles, bed=None, scalars=None):
        """Offer one frame; returns True if it was queued, False if throttled, dropped or closed.

        ``particles``: a dict (or an object such as a core ``State``) with ``pos`` (N, 2)
        [x, z], ``kind`` (N,) and, when colouring by them, ``vel`` (N, 2) and ``p`` (N,).
        ``bed``: ``(x, zb, zb0)`` arrays (zb0 may be None) or None. Either may be a callable
        returning it (e.g. ``twin.particles``), called only when the frame is taken. The
        arrays are copied before this returns. ``scalars``: name -> float, logged with the
        frame; when the frame is not taken they go the way of :meth:`log_scalars`.
        """
        if self._closed:
            return False
        t = float(sim_time)
        with self._lock:
            take, nxt = self._due(t, self._next_frame, self._last_frame_t, self.fps)
            if not take:
                self.throttled += 1
            elif not self.block and self._frames.full():
                self.dropped += 1
                take = False
            else:
                self._next_frame, self._last_frame_t = nxt, t
        if not take:
            if scalars:
                self.log_scalars(t, step, scalars)
            return False
        item = self._copy_frame(t, int(step), particles, bed, scalars)
        try:
            if self.block:
                while not self._closed:
                    try:
                        self._frames.put(item, timeout=0.5)
                        break
                    except queue.Full:
                        continue
                else:
                    return False
            else:
                self._frames.put_nowait(item)
        except queue.Full:
            with self._lock:
                self.dropped += 1
            return False
        return True

    def _copy_frame(self, t, step, particles, bed, scalars):
        if callable(particles):
            particles = particles()
        if callable(bed):
            bed = bed()
        pos = _flip(_field(particles, 'pos'))               # a copy, float32, z flipped
        kind = np.array(_field(particles, 'kind'), dtype=np.uint8)
        value = None
        if self.color_by == 'speed':
            vel = _field(particles, 'vel')
            if vel is not None:
                value = np.array(vel, dtype=np.float32)
        elif self.color_by == 'pressure':
            p = _field(particles, 'p')
            if p is not None:
                value = np.array(p, dtype=np.float32)
        elif self.color_by == 'head':
            p = _field(particles, 'p')
            if p is not None and self.rho_g > 0.0:
                z = np.asarray(_field(particles, 'pos'))[:, 1]
                value = (np.asarray(p, float) / self.rho_g + z).astype(np.float32)
        bed_copy = None
        if bed is not None:
            x, zb = bed[0], bed[1]
            zb0 = bed[2] if len(bed) > 2 else None
            bed_copy = (np.array(x, np.float32), np.array(zb, np.float32),
                        None if zb0 is None else np.array(zb0, np.float32))
        sc = None
        if scalars:
            sc = {str(k): float(v) for k, v in scalars.items() if _is_number(v)}
        return (t, step, pos, kind, value, bed_copy, sc)

    def log_scalars(self, sim_time, step, scalars):
        """Record scalars (name -> float) at ``sim_time``; throttled by ``scalar_fps`` (0: all).

        Cheap: the samples go into a buffer that the worker sends in columns. Returns True if
        they were taken.
        """
        if self._closed:
            return False
        t = float(sim_time)
        with self._lock:
            take, nxt = self._due(t, self._next_scalar, self._last_scalar_t, self.scalar_fps)
            if take:
                self._next_scalar, self._last_scalar_t = nxt, t
        if not take:
            return False
        self._push_scalars(t, int(step), scalars)
        return True

    def _push_scalars(self, t, step, scalars):
        for k, v in scalars.items():
            if _is_number(v):
                if len(self._scalars) >= _SCALAR_BUFFER:
                    self.scalars_dropped += 1
                    continue
                self._scalars.append((t, step, str(k), float(v)))

    def log_static(self, geometry, names=None, colors=None):
        """Structure and nozzle outlines ([x, z] polylines, each (M, 2)) as static data."""
        if self._closed:
            return
        geometry = [np.asarray(g, float) for g in geometry]
        if names is None:
            names = [f'part_{i}' for i in range(len(geometry))]
        if len(names) != len(geometry):
            raise ValueError('log_static: one name per polyline')
        self._control.append(('static', geometry, list(names), colors))

    def close(self, timeout=None):
        """Write what is queued, flush and close the recording. Idempotent; returns quickly
        enough for a signal handler or atexit (at most ``timeout``, default close_timeout, s).
        """
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        try:
            self._frames.put_nowait(_STOP)
        except queue.Full:
            pass
        try:
            atexit.unregister(self._atexit)
        except Exception:               # interpreter shutting down
            pass
        if threading.current_thread() is not self._thread:
            self._thread.join(self.close_timeout if timeout is None else timeout)
            if self._thread.is_alive():
                log.warning('rerun logger: the worker did not finish within the timeout; '
                            'the recording may be incomplete')

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    @property
    def closed(self):
        return self._closed

    @property
    def ready(self):
        """True once the worker has opened the sinks."""
        return self._ready.is_set()

    def stats(self):
        return {'logged': self.logged, 'dropped': self.dropped, 'throttled': self.throttled,
                'errors': self.errors, 'scalars_dropped': self.scalars_dropped}

    # ------------------------------------------------------------------ worker side
    def _open(self):
        rec = rr.RecordingStream(self.app_id, recording_id=self._recording_id)
        sinks = []
        if self.path is not None:
            sinks.append(rr.FileSink(self.path))
        if self.url is not None:
            sinks.append(rr.GrpcSink(self.url))
        if len(sinks) == 1 and self.path is not None:
            rec.save(self.path, default_blueprint=self._blueprint)
        elif len(sinks) == 1:
            rec.connect_grpc(self.url, default_blueprint=self._blueprint)
        else:
            rec.set_sinks(*sinks, default_blueprint=self._blueprint)
        if self._name:
            rec.send_recording_name(self._name)
        for name, (label, color) in SERIES_STYLE.items():
            rec.log(f'{SERIES}/{name}', rr.SeriesLines(names=label, colors=[color], widths=2.0),
                    static=True)
            self._styled.add(name)
        rec.log(DROPPED, rr.SeriesLines(names='dropped frames', colors=[(120, 120, 120)]),
                static=True)
        return rec

    def _run(self):
        try:
            self._rec = self._open()
        except Exception as e:         # e.g. an unusable URL: count, keep the caller running
            self.errors += 1
            self.last_error = repr(e)
            log.warning('rerun logger: cannot open the recording: %s', e)
            self._ready.set()
            self._drain_forever()
            return
        self._ready.set()
        idle = 0.2
        while True:
            self._do_control()
            try:
                item = self._frames.get(timeout=idle)
            except queue.Empty:
                self._guarded(self._send_scalars)
                if self._stop.is_set():
                    break
                continue
            if item is _STOP:
                # write what is still queued (put before close)
                while True:
                    try:
                        rest = self._frames.get_nowait()
                    except queue.Empty:
                        break
                    if rest is not _STOP:
                        self._guarded(self._write_frame, rest)
                break
            self._guarded(self._write_frame, item)
            self._guarded(self._send_scalars)
        self._do_control()
        self._guarded(self._send_scalars)
        self._finish()

    def _drain_forever(self):
        while not self._stop.is_set():
            try:
                self._frames.get(timeout=0.2)
            except queue.Empty:
                pass
        self._control.clear()
        self._scalars.clear()

    def _finish(self):
        rec = self._rec
        try:
            rec.flush(timeout_sec=max(0.5, self.close_timeout - 1.0))
        except Exception as e:
            log.warning('rerun logger: flush failed: %s', e)
        try:
            rec.disconnect()
        except Exception as e:
            log.warning('rerun logger: disconnect failed: %s', e)

    def _guarded(self, fn, *args):
        try:
            fn(*args)
        except Exception as e:
            self.errors += 1
            if self.last_error is None:
                log.warning('rerun logger: a frame could not be logged: %r', e)
            self.last_error = repr(e)

    def _do_control(self):
        while self._control:
            item = self._control.popleft()
            if item[0] == 'static':
                self._guarded(self._write_static, *item[1:])

    def _write_static(self, geometry, names, colors):
        rec = self._rec
        for i, (g, name) in enumerate(zip(geometry, names)):
            if colors is not None:
                color = colors[i]
            elif 'nozzle' in str(name).lower():
                color = NOZZLE_COLOR
            else:
                color = GEOMETRY_COLOR
            rec.log(f'{GEOMETRY}/{entity_name(name)}',
                    rr.LineStrips2D([_flip(g)], colors=[color], radii=[self.dx / 4],
                                    labels=[str(name)], draw_order=60.0),
                    static=True)

    def _write_frame(self, item):
        t, step, pos, kind, value, bed, scalars = item
        rec = self._rec
        rec.set_time(SIM_TIME, duration=t)
        rec.set_time(STEP, sequence=step)
        radius = self.dx / 2.0
        colours = None
        if value is not None:
            vmin = 0.0
            moving = ~np.isin(kind, SOLID_KINDS)
            if value.ndim == 2:
                value = np.hypot(value[:, 0], value[:, 1])
                vmax = self.speed_max
            elif self.color_by == 'head':
                # the head's range over the frame's water and sand
                vmax = 0.0
                if moving.any():
                    vmin = float(np.nanmin(value[moving]))
                    vmax = float(np.nanmax(value[moving]))
            else:
                vmax = self.pressure_max
            if not vmax > vmin:
                vmax = float(np.nanmax(value[moving])) if moving.any() else 1.0
            colours = colormap(value, vmax, vmin)
        present = np.unique(kind)
        self._seen_kinds.update(int(k) for k in present)
        for k in sorted(self._seen_kinds):
            mask = kind == k
            name = KIND_NAMES.get(k, f'kind_{k}')
            if colours is not None and k not in SOLID_KINDS:
                c = colours[mask]
            else:
                c = [KIND_COLORS.get(k, OTHER_KIND_COLOR)]
            rec.log(f'{PARTICLES}/{name}',
                    rr.Points2D(pos[mask], radii=[radius], colors=c,
                                draw_order=KIND_DRAW_ORDER.get(k, 35.0)))
        if bed is not None:
            x, zb, zb0 = bed
            if zb0 is not None and (self._bed0 is None or self._bed0[0].shape != x.shape or
                                    not np.array_equal(self._bed0[1], zb0)):
                self._bed0 = (x, zb0)
                rec.log(BED_INITIAL, rr.LineStrips2D(
                    [_flip(np.column_stack([x, zb0]))], colors=[BED_INITIAL_COLOR],
                    radii=[self.dx / 6], labels=['initial bed'], draw_order=50.0), static=True)
            rec.log(BED_CURRENT, rr.LineStrips2D(
                [_flip(np.column_stack([x, zb]))], colors=[BED_CURRENT_COLOR],
                radii=[self.dx / 4], draw_order=51.0))
        if scalars:
            for k, v in scalars.items():
                self._scalars.append((t, step, k, v))
        rec.log(DROPPED, rr.Scalars(float(self.dropped)))
        self.logged += 1

    def _log_static(self, path, archetype):
        self._rec.log(path, archetype, static=True)

    def _send_scalars(self):
        if not self._scalars:
            return
        rows = {}
        while self._scalars:
            try:
                t, step, name, v = self._scalars.popleft()
            except IndexError:
                break
            rows.setdefault(name, []).append((t, step, v))
        rec = self._rec
        for name, r in rows.items():
            path = f'{SERIES}/{entity_name(name)}'
            if name not in self._styled:
                self._styled.add(name)
                self._guarded(self._log_static, path, rr.SeriesLines(names=name))
            arr = np.array(r, dtype=float)
            self._guarded(rec.send_columns, path,
                          [rr.TimeColumn(SIM_TIME, duration=arr[:, 0]),
                           rr.TimeColumn(STEP, sequence=arr[:, 1].astype(np.int64))],
                          rr.Scalars.columns(scalars=arr[:, 2]))


def logger_from_config(cfg, path=None, connect=None, **overrides):
    """A :class:`RerunLogger` set up from the ``rerun.*`` entries of a flat parameter dict (and
    ``solver.dx``), or None when neither a file nor a viewer is asked for. ``path`` and
    ``connect`` (e.g. from ``--rerun`` / ``--rerun-connect``) take precedence over
    ``rerun.file`` and ``rerun.connect``; ``overrides`` go to the constructor."""
    path = path or cfg.get('rerun.file') or None
    connect = connect or cfg.get('rerun.connect') or None
    if path is None and connect is None:
        return None
    kw = {'fps': cfg.get('rerun.fps', 10.0), 'scalar_fps': cfg.get('rerun.scalar_fps', 0.0),
          'color_by': cfg.get('rerun.color_by', 'kind'),
          'queue_size': cfg.get('rerun.queue_size', 4),
          'speed_max': cfg.get('rerun.speed_max', 0.0),
          'pressure_max': cfg.get('rerun.pressure_max', 0.0),
          'allow_remote': cfg.get('rerun.allow_remote', False),
          'dx': cfg.get('solver.dx', 0.01),
          'rho_g': cfg.get('solver.rho0', 1000.0) * cfg.get('solver.gravity', 9.81)}
    kw.update(overrides)
    return RerunLogger(path=path, connect=connect, **kw)


def _is_number(v):
    if isinstance(v, bool):
        return True
    if isinstance(v, (int, float, np.integer, np.floating)):
        return True
    return False


# ---------------------------------------------------------------------------------- reading
def read_recording(path):
    """Read an ``.rrd`` back with Rerun's reader into plain numpy data.

    Returns ``{entity_path: {'static': {component: value}, 'sim_time': (n,) s, 'step': (n,),
    'components': {component: [per-row value]}}}``, temporal rows sorted by sim_time.
    Positions are returned as [x, z] (the scene's flip undone); a row's ``Points2D:positions``
    is an (n, 2) array, ``LineStrips2D:strips`` a list of (m, 2) arrays, ``Scalars:scalars`` a
    float. Works on files without a footer too (a recording cut short).
    """
    import pyarrow as pa
    from rerun.chunk import RrdReader

    out = {}
    with warnings.catch_warnings():         # a file without footer reads fine as a stream
        warnings.filterwarnings('ignore', message='.*no footer.*')
        reader = RrdReader(os.fspath(path))
    for chunk in reader.stream():
        rb = chunk.to_record_batch()
        ent = chunk.entity_path
        e = out.setdefault(ent, {'static': {}, 'sim_time': [], 'step': [], 'components': {}})
        names = [n for n in rb.schema.names
                 if not n.startswith('rerun.') and n not in (SIM_TIME, STEP, 'log_time',
                                                             'log_tick')]
        if chunk.is_static:
            for name in names:
                e['static'][name] = _rows(rb.column(name), name, ent)[-1]
            continue
        n = rb.num_rows
        if SIM_TIME in rb.schema.names:
            td = rb.column(SIM_TIME).cast(pa.int64()).to_numpy(zero_copy_only=False)
            e['sim_time'].append(td * 1e-9)
        else:
            e['sim_time'].append(np.full(n, np.nan))
        if STEP in rb.schema.names:
            e['step'].append(rb.column(STEP).cast(pa.int64()).to_numpy(zero_copy_only=False))
        else:
            e['step'].append(np.full(n, -1, np.int64))
        start = sum(len(a) for a in e['sim_time'][:-1])
        for name in names:
            rows = _rows(rb.column(name), name, ent)
            col = e['components'].setdefault(name, [])
            col.extend([None] * (start - len(col)))        # a component absent in earlier rows
            col.extend(rows)
    for e in out.values():
        t = np.concatenate(e['sim_time']) if e['sim_time'] else np.zeros(0)
        s = np.concatenate(e['step']) if e['step'] else np.zeros(0, np.int64)
        order = np.argsort(t, kind='stable')
        e['sim_time'] = t[order]
        e['step'] = s[order]
        comps = {}
        for k, v in e['components'].items():
            v = v + [None] * (len(t) - len(v))
            comps[k] = [v[i] for i in order]
        e['components'] = comps
    return out


def _rows(col, name, ent):
    """Per-row values of a component column (list arrays) as numpy."""
    import pyarrow as pa
    scene = ent.lstrip('/').startswith(SCENE)
    rows = []
    t = col.type
    if pa.types.is_list(t) and pa.types.is_fixed_size_list(t.value_type):
        width = t.value_type.list_size
        lengths = col.value_lengths().fill_null(0).to_numpy(zero_copy_only=False)
        flat = col.flatten().flatten().to_numpy(zero_copy_only=False).reshape(-1, width)
        if scene and width == 2:
            flat = flat * np.array([1.0, -1.0], flat.dtype)
        offs = np.concatenate([[0], np.cumsum(lengths)])
        rows = [flat[offs[i]:offs[i + 1]] for i in range(len(col))]
    elif pa.types.is_list(t) and pa.types.is_list(t.value_type) and \
            pa.types.is_fixed_size_list(t.value_type.value_type):
        for r in col.to_pylist():
            strips = [np.asarray(s, float).reshape(-1, 2) for s in (r or [])]
            if scene:
                strips = [s * np.array([1.0, -1.0]) for s in strips]
            rows.append(strips)
    elif pa.types.is_list(t) and (pa.types.is_floating(t.value_type) or
                                  pa.types.is_integer(t.value_type)):
        for r in col.to_pylist():
            if r is None:
                rows.append(None)
            elif name.endswith(':scalars') and len(r) == 1:
                rows.append(float(r[0]))
            else:
                rows.append(np.asarray(r))
    else:
        rows = col.to_pylist()
    if name.endswith(':colors'):
        rows = [_unpack_rgba(r) for r in rows]
    return rows


def _unpack_rgba(packed):
    """Rerun's packed 0xRRGGBBAA colours -> (n, 4) uint8."""
    if packed is None:
        return None
    a = np.asarray(packed, dtype=np.uint32).reshape(-1)
    return np.stack([(a >> 24) & 255, (a >> 16) & 255, (a >> 8) & 255, a & 255],
                    axis=1).astype(np.uint8)


def frame_times(rec, entity=None):
    """Sim times of the particle frames in a :func:`read_recording` result."""
    if entity is None:
        ents = [e for e in rec if e.lstrip('/').startswith(PARTICLES + '/')]
        if not ents:
            return np.zeros(0)
        return np.unique(np.concatenate([rec[e]['sim_time'] for e in ents]))
    return rec[entity]['sim_time']
