"""Every tunable of isph_twin, declared once.

Each :class:`Param` carries its name, unit, default, allowed range (or choices) and a description.
Config files (``config/*.yaml``, ROS ``ros__parameters`` layout), the command line and, later, the
ROS parameters of the node are all derived from :data:`PARAMS`; nothing else declares a tunable.

Names are dotted (``solver.alpha``); in YAML they nest (``solver: {alpha: 0.01}``), which is also
how ROS 2 reads nested parameter files. Units are SI (REP-103).
"""

from dataclasses import dataclass
import math
import os
import re
import sys

import yaml


class ConfigError(ValueError):
    """A configuration that cannot be used as given (an invalid value, a case that builds no
    fluid, a node that cannot start with it); the message says why."""


@dataclass(frozen=True)
class Param:
    """Declaration of one tunable."""

    name: str
    unit: str
    default: object
    description: str
    lo: float = None
    hi: float = None
    choices: tuple = None

    @property
    def type(self):
        return type(self.default)

    def validate(self, value):
        """Return ``value`` coerced to the declared type; raise ValueError with a reason."""
        t = self.type
        if t is bool:
            if not isinstance(value, bool):
                raise ValueError(f'{self.name}: expected a boolean, got {value!r}')
            return value
        if t is str:
            if not isinstance(value, str):
                raise ValueError(f'{self.name}: expected a string, got {value!r}')
            if self.choices and value not in self.choices:
                raise ValueError(f'{self.name}: {value!r} is not one of {list(self.choices)}')
            return value
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f'{self.name}: expected a number [{self.unit}], got '
                             f'{_short(value)}')
        try:
            as_float = float(value)
        except OverflowError:           # an int beyond the float range
            raise ValueError(f'{self.name}: {_short(value)} is out of range') from None
        if not math.isfinite(as_float):
            raise ValueError(f'{self.name}: must be finite, got {value!r}')
        if t is int:
            if isinstance(value, float) and not value.is_integer():
                raise ValueError(f'{self.name}: expected an integer, got {value!r}')
            value = int(value)
        else:
            value = as_float
        if self.lo is not None and value < self.lo:
            raise ValueError(f'{self.name}: {value} [{self.unit}] is below the minimum {self.lo}')
        if self.hi is not None and value > self.hi:
            raise ValueError(f'{self.name}: {value} [{self.unit}] is above the maximum {self.hi}')
        return value


def _short(value, n=60):
    """repr() of a value for an error message, cut to ``n`` characters."""
    try:
        text = repr(value)
    except ValueError:                  # an int too long to print
        text = f'<{type(value).__name__}>'
    return text if len(text) <= n else text[:n - 3] + '...'


def _p(name, unit, default, description, lo=None, hi=None, choices=None):
    return Param(name, unit, default, description, lo, hi, choices)


PARAMS = {p.name: p for p in [
    # --- run / case selection
    _p('case', '-', 'dam_break', 'Named case to build (geometry and forcing).',
       choices=('dam_break', 'hydrostatic', 'poiseuille', 'seepage', 'taylor_green',
                'vertical_jet', 'seawall_overflow', 'pipeline_scour')),
    _p('duration', 's', 1.0, 'Simulated time to run.', 0.0, 1.0e6),
    _p('output_interval', 's', 0.05, 'Simulated time between recorded outputs.', 1.0e-4, 1.0e4),
    # --- discretisation
    _p('solver.dx', 'm', 0.01, 'Initial particle spacing.', 1.0e-5, 10.0),
    _p('solver.h_factor', '-', 1.3,
       'Smoothing length over spacing, h/dx (Wendland C2 support is 2h).', 1.0, 2.0),
    _p('solver.dt', 's', 0.0,
       'Fixed time step; 0 selects an adaptive step from the CFL, viscous and body-force limits. '
       'A fixed step that violates a limit is reported every step it does.', 0.0, 1.0),
    _p('solver.cfl', '-', 0.2, 'Courant number of the adaptive step, dt <= cfl h / |v|max.',
       0.01, 1.0),
    _p('solver.dt_max', 's', 2.0e-3, 'Upper bound of the adaptive step.', 1.0e-7, 1.0),
    # --- fluid
    _p('solver.rho0', 'kg/m^3', 1000.0, 'Reference density of water.', 500.0, 2000.0),
    _p('solver.nu', 'm^2/s', 1.0e-6, 'Kinematic viscosity (laminar, Morris 1997 operator).',
       0.0, 10.0),
    _p('solver.sps_cs', '-', 0.0,
       'Smagorinsky constant C_s of the sub-particle-scale eddy viscosity nu_t = (C_s dx)^2 |S| '
       '(Gotoh, Shibahara & Sakai 2001; Shao & Gotoh 2005; |S| = sqrt(2 S:S) of the '
       'renormalised velocity gradient), added to nu in the viscous term; 0 switches it off '
       '(laminar), 0.1-0.2 is the usual range.', 0.0, 0.5),
    _p('solver.gravity', 'm/s^2', 9.81, 'Magnitude of gravity, acting along -z.', 0.0, 100.0),
    _p('solver.body_force_x', 'm/s^2', 0.0,
       'Extra body acceleration along +x (drives channel flows).', -100.0, 100.0),
    # --- stabilised ISPH
    _p('solver.alpha', '-', 0.01,
       'Density-relaxation coefficient of the stabilised PPE (Asai et al. 2012); 0 gives the '
       'divergence-free projection.', 0.0, 1.0),
    _p('solver.surface_beta', '-', 0.95,
       'Free-surface threshold: a fluid particle whose kernel number density is below beta '
       'times the full-support value gets the Dirichlet condition P = 0.', 0.5, 0.999),
    _p('solver.surface_ramp', '-', 0.1,
       'Width w of a number-density ramp below surface_beta over which a free-surface row of '
       'the PPE turns gradually into a solved row instead of switching at beta: a row (water, '
       'bed sand or rock) with (beta - w) n0 <= n < beta n0 keeps the surface condition '
       'everywhere else, but in the PPE it gets the interior equation (without the '
       'density-relaxation term, its deficit being the truncated kernel) plus a tie to its '
       'surface value of '
       'weight (1 - theta)/theta times its diagonal, theta = (n/n0 - beta + w)/w (symmetric; '
       'a flag that flips in one step moved the pressure by about rho0 g dx there). 0: the '
       'hard switch.', 0.0, 0.4),
    _p('solver.surface_offset', '-', True,
       'Give free-surface particles the hydrostatic pressure half a spacing below the surface '
       '(rho0 g max(0, n_z) dx/2) instead of P = 0 at their centres.'),
    _p('solver.eta2', '-', 0.01,
       'Regularisation eta^2/h^2 in the Laplacian denominators r^2 + eta^2.', 1.0e-4, 0.1),
    _p('solver.wall_bc', '-', 'no_slip', 'Wall condition for the viscous term.',
       choices=('no_slip', 'slip')),
    _p('solver.shifting', '-', 2.0,
       'Particle-shifting coefficient A of D = A h |v| dt (Lind et al. 2012, Skillen et al. '
       '2013); 0 switches shifting off.', 0.0, 20.0),
    _p('solver.surface_xsph', '-', 0.1,
       'XSPH velocity-smoothing coefficient on free-surface particles (Monaghan 1989): damps '
       'the grid-scale oscillation of the surface row, which the prescribed surface pressure '
       'leaves undamped (0 switches it off).', 0.0, 1.0),
    _p('solver.clamp_negative_pressure', '-', True,
       'Set negative PPE pressures to zero before the corrector (free-surface flows; as MPS '
       'does). Switch off for closed or periodic flows.'),
    _p('solver.serial_below', 'particles', 5000,
       'Below this many particles the numba passes of the step and the neighbour search run on '
       'one thread (the same results): a parallel region costs thread wake-up and barriers that '
       'outweigh its work at small sizes, and far more when the cores are shared; 0: always '
       'parallel.', 0, 1000000000),
    # --- pressure solve
    _p('solver.ppe_tol', '-', 1.0e-5, 'Relative residual at which CG stops.', 1.0e-12, 1.0e-1),
    _p('solver.ppe_maxiter', '-', 300, 'Iteration limit of the PPE solve.', 1, 100000),
    _p('solver.amg', '-', 'rs_numba',
       'PPE preconditioner: rs_numba (Ruge-Stueben hierarchy, numba V-cycle and CG), '
       'ruge_stuben or smoothed_aggregation (pyamg cycles in scipy CG), jacobi.',
       choices=('rs_numba', 'ruge_stuben', 'smoothed_aggregation', 'jacobi')),
    _p('solver.amg_rebuild_every', 'steps', 20,
       'Rebuild the multigrid hierarchy (and re-sort particles by cell) every N steps; the old '
       'hierarchy preconditions the new matrices in between.', 1, 1000),
    # --- porous media (unified formulation)
    _p('porous.gamma_p', '-', 0.34,
       'Added-mass coefficient: C_r = 1 + gamma_p (1 - eps)/eps (van Gent 1995).', 0.0, 2.0),
    _p('porous.ergun_a', '-', 150.0,
       'Linear (Darcy) coefficient A of a = A nu (1-eps)^2/(eps^3 d^2) (Ergun 1952: 150).',
       0.0, 1.0e5),
    _p('porous.ergun_b', '-', 1.75,
       'Quadratic (Forchheimer) coefficient B of b = B (1-eps)/(eps^3 d) (Ergun 1952: 1.75).',
       0.0, 1.0e3),
    # --- case: dam break (Martin & Moyce 1952, n^2 = 2)
    _p('dam_break.width', 'm', 0.05715, 'Initial water-column width a (2.25 in).', 1.0e-3, 100.0),
    _p('dam_break.height_ratio', '-', 2.0, 'Column height over width (n^2).', 0.1, 10.0),
    _p('dam_break.tank_length', '-', 5.0, 'Tank length over column width.', 1.0, 100.0),
    # --- case: hydrostatic tank
    _p('hydrostatic.width', 'm', 0.4, 'Tank width.', 1.0e-3, 100.0),
    _p('hydrostatic.depth', 'm', 0.4, 'Water depth H.', 1.0e-3, 100.0),
    # --- case: transient Poiseuille (Morris, Fox & Zhu 1997)
    _p('poiseuille.gap', 'm', 1.0e-3, 'Channel gap L between the plates.', 1.0e-6, 10.0),
    _p('poiseuille.length', 'm', 0.5e-3, 'Periodic channel length.', 1.0e-6, 10.0),
    # --- case: seepage through a porous layer
    _p('seepage.length', 'm', 0.2, 'Length of the periodic porous channel.', 1.0e-3, 100.0),
    _p('seepage.height', 'm', 0.1, 'Height of the porous layer between the walls.', 1.0e-3, 100.0),
    _p('seepage.porosity', '-', 0.4, 'Porosity eps of the layer.', 0.05, 1.0),
    _p('seepage.grain_d', 'm', 0.005, 'Grain diameter of the porous layer.', 1.0e-5, 1.0),
    _p('seepage.head_gradient', '-', 0.05,
       'Imposed hydraulic gradient i (body force i g along x).', 0.0, 10.0),
    # --- case: Taylor-Green vortex (doubly periodic box)
    _p('taylor_green.length', 'm', 1.0, 'Side L of the periodic box (one vortex period).',
       1.0e-4, 100.0),
    _p('taylor_green.speed', 'm/s', 1.0, 'Initial velocity amplitude U.', 1.0e-6, 100.0),
    _p('taylor_green.reynolds', '-', 100.0,
       'Reynolds number U L / nu; sets the viscosity of this case.', 1.0, 1.0e5),
    # --- pressure probes (issue 16)
    _p('probes.points', '-', '',
       'Pressure probes, "x,z; x,z; ..." [m] in the model frame (on or next to a wall face): '
       'sampled after every step by kernel interpolation of the water pressure '
       '(isph_twin.core.probes) and written to probes.csv, and as probe_0, probe_1, ... '
       'into series.csv; the node publishes each as probe_pressure_<k>; empty: none.'),
    _p('probes.atmosphere', 'Pa', 101325.0,
       'Atmospheric pressure added to the gauge pressure of the probes in the '
       'sensor_msgs/FluidPressure messages of the node and the MCAP (whose definition is '
       'absolute pressure); probes.csv and series.csv stay gauge. 0 publishes gauge '
       'pressure.', 0.0, 2.0e5),
    # --- scour cases: idling when nothing flows
    _p('idle_speed', 'm/s', 0.01,
       'Scour cases: when the driving inflow is zero and no particle moves faster than this, '
       'the state cannot change any more (no scour, settled water); the model then skips steps '
       'and lets time jump ahead (0 never idles).', 0.0, 10.0),
    _p('idle_interval', 's', 0.1, 'Simulated time one idle step skips.', 1.0e-4, 100.0),
    # --- scour cases: the driving input
    _p('forcing.factor', '-', 1.0,
       'Factor on the recorded or streamed driving input (a bag read by isph-twin run, the '
       '/water_level or /inflow of the node): the water level above the model datum or the '
       'inflow velocity is multiplied by it before it drives the case; ensembles use it for the '
       'uncertainty of the transfer of a bag (e.g. -30 %/+50 % on the Kamaishi level). The '
       'constant input of the configuration is not scaled.', 0.01, 100.0),
    # --- sand bed and scour criterion (seed equation 3; NOTES-science)
    _p('sand.grain_diameter', 'm', 0.84e-3, 'Grain diameter d (seed: 0.084 cm).', 1.0e-5, 0.1),
    _p('sand.grain_density', 'kg/m^3', 1600.0,
       'Grain density rho_sp (seed: 1.6 g/cm^3; quartz is 2650).', 1001.0, 10000.0),
    _p('sand.porosity', '-', 0.4,
       'Bed porosity eps of the sand (unified porous formulation: C_r, Ergun resistance).',
       0.2, 0.9),
    _p('sand.friction', '-', 1.0, 'Friction coefficient mu_f of a grain on the bed.', 0.0, 5.0),
    _p('sand.shielding', '-', 0.4,
       'Shielding coefficient eps_s: exposed fraction of the frontal area of a grain.',
       0.01, 1.0),
    _p('sand.drag_coefficient', '-', 0.4, 'Drag coefficient C_D of a bed grain.', 0.0, 10.0),
    _p('sand.lift_coefficient', '-', 0.4, 'Lift coefficient C_L of a bed grain.', 0.0, 10.0),
    _p('sand.area_factor', '-', math.pi / 4.0,
       'A2: frontal area = A2 d^2 (sphere: pi/4).', 1.0e-3, 10.0),
    _p('sand.volume_factor', '-', math.pi / 6.0,
       'A3: grain volume = A3 d^3 (sphere: pi/6).', 1.0e-3, 10.0),
    _p('sand.fall_velocity', 'm/s', 0.0,
       'Settling velocity of suspended sand; 0 computes it from d, rho_sp and nu by Rubey '
       '(1933).', 0.0, 10.0),
    _p('sand.repose_angle', 'rad', 0.611,
       'Angle of repose of the submerged sand (0.611 rad = 35 deg); steeper bed slopes '
       'collapse (avalanche).', 0.1, 1.5),
    _p('sand.pickup', '-', 'van_rijn',
       'How fast grains leave a bed whose tangential velocity exceeds u_bc: van_rijn (pick-up '
       'rate of van Rijn 1984 with the excess T = (u_t^2 - u_bc^2)/u_bc^2) or instant (every '
       'exposed grain at once, one layer per step).', choices=('van_rijn', 'instant')),
    _p('sand.pickup_coefficient', '-', 0.00033,
       'Coefficient of the van Rijn (1984) pick-up rate E = c rho_sp sqrt((s - 1) g d) '
       'D*^0.3 T^1.5 (his value 0.00033, fitted to flume beds at the grain scale); the one '
       'free coefficient of the erosion law (issue 14: calibrated on a measured scour, then '
       'the same for every case).', 0.0, 1.0),
    _p('sand.water_gap', '-', 0.8,
       'Closest approach of a water particle to a bed grain, over dx (the skeleton is '
       'impenetrable to particles; water still seeps through the bed as Darcy flow).',
       0.0, 1.0),
    _p('sand.reference_height', 'm', 0.005,
       'Height above the bed surface at which the criterion u_bc holds. The near-bed velocity '
       'is sampled about dx/2 above the bed (its kernel-weighted height z_s) and carried to '
       'this height by the log law of a rough bed, u(z_ref) = u(z_s) ln(z_ref/z0)/ln(z_s/z0), '
       'z0 = 2.5 d/30 (Nikuradse), so the criterion does not change with dx. 5 mm is where the '
       'seed (dx = 1 cm) took it, the first water particle above a bed grain; there the '
       'log-law velocity of a bed at the Shields threshold (Soulsby 1997) is 0.13 m/s for the '
       'reference sand (u_bc 0.14 m/s). 0 compares the sampled velocity as it is '
       '(dx-dependent).', 0.0, 1.0),
    _p('sand.resolution_error', 'm', 0.0,
       'Estimated resolution error of the maximum scour depth at this configuration (from a '
       'study at three spacings, README "Converged answers"); reported with the depth in '
       'summary.json, the CLI and the node diagnostics. 0: not estimated (reported as such).',
       0.0, 100.0),
    _p('sand.piping', '-', True,
       'Let a surface grain go when the seepage leaving the bed there exceeds the critical '
       'hydraulic gradient i_c = (rho_sp/rho0 - 1)(1 - eps) (Terzaghi; heave and piping, the '
       'tunnel erosion under a pipeline); the upward gradient of the head P/(rho0 g) + z of the '
       'pore water between the sand sites 1 and 3 below the grain, averaged over '
       'sand.piping_time.'),
    _p('sand.piping_time', 's', 0.1,
       'Averaging time of the exit gradient for the piping criterion: the seepage acts through '
       'its mean, not the step-to-step pressure noise of the projection (in the pipeline case '
       'at D/dx = 10 instantaneous peaks of 0.5-1 against means under 0.06).', 1.0e-4, 100.0),
    _p('sand.erosion', '-', True,
       'Let surface grains detach when the tangential velocity exceeds u_bc; off keeps the '
       'bed fixed (it still seeps).'),
    # --- case: vertical plane jet on a sand bed (Akashi & Saito 1980; seed section 3.2)
    _p('vertical_jet.nozzle_width', 'm', 0.1, 'Jet (nozzle) width B.', 1.0e-3, 10.0),
    _p('vertical_jet.velocity', 'm/s', 0.74, 'Jet exit velocity u0 (when no input drives it).',
       0.0, 20.0),
    _p('vertical_jet.height_ratio', '-', 5.0, 'Nozzle-to-bed distance over jet width, h/B.',
       0.5, 50.0),
    _p('vertical_jet.tank_width', 'm', 2.0, 'Inner width of the tank.', 0.01, 100.0),
    _p('vertical_jet.bed_depth', 'm', 0.3, 'Depth of the sand bed.', 0.01, 100.0),
    _p('vertical_jet.water_depth', 'm', 0.8,
       'Water depth above the bed = height of the overflow weirs at the tank walls.',
       0.01, 100.0),
    _p('vertical_jet.ramp_time', 's', 0.5,
       'The inflow ramps linearly from 0 to its value over this time (no impulsive start).',
       0.0, 100.0),
    # --- case: overflow of a seawall onto a sand ground (the application)
    _p('seawall.forcing', '-', 'water_level',
       'What drives the overflow: the sea-side water level (Honma weir formula) or an inflow '
       'velocity at the crest.', choices=('water_level', 'inflow')),
    _p('seawall.crest_height', 'm', 0.2, 'Crest height z_c above the landward ground.',
       0.01, 100.0),
    _p('seawall.crest_width', 'm', 0.1, 'Crest width of the seawall.', 0.01, 100.0),
    _p('seawall.land_length', 'm', 1.2, 'Length of the landward sand ground modelled.',
       0.05, 1000.0),
    _p('seawall.bed_depth', 'm', 0.12, 'Depth of the landward sand layer.', 0.01, 100.0),
    _p('seawall.water_level', 'm', 0.26,
       'Sea-side water level above the landward ground when no input drives the model.',
       -100.0, 100.0),
    _p('seawall.weir_coefficient', '-', 0.35,
       'Honma complete-overflow coefficient c of q = c h1 sqrt(2 g h1).', 0.1, 1.0),
    _p('seawall.inflow_depth', 'm', 0.03,
       'Depth of the crest inlet when the model is driven by an inflow velocity.',
       0.001, 100.0),
    _p('seawall.ramp_time', 's', 0.2,
       'The overflow discharge ramps linearly from 0 over this time after the start.',
       0.0, 1000.0),
    _p('seawall.mound_length', 'm', 0.0,
       'Length of a porous rubble mound on the landward toe (0: none).', 0.0, 100.0),
    _p('seawall.mound_height', 'm', 0.04, 'Height of the rubble mound above the ground.',
       0.0, 100.0),
    _p('seawall.mound_porosity', '-', 0.45, 'Porosity of the rubble mound.', 0.2, 0.9),
    _p('seawall.mound_stone', 'm', 0.01, 'Stone diameter of the rubble mound.', 1.0e-4, 10.0),
    # --- case: scour below a pipeline in a steady current (Mao 1986)
    _p('pipeline.diameter', 'm', 0.05, 'Pipe diameter D (Mao 1986: 0.05 m).', 1.0e-3, 10.0),
    _p('pipeline.velocity', 'm/s', 0.35,
       'Depth-averaged velocity of the undisturbed current when no input drives it (Mao 1986 '
       'as reported by Liang, Cheng & Li 2005 and Mathieu et al. 2019: about 0.35 m/s).',
       0.0, 10.0),
    _p('pipeline.water_depth', 'm', 0.23,
       'Water depth from the initial bed to the rigid lid (the sedFoam Mao case: 0.23 m).',
       0.01, 100.0),
    _p('pipeline.length', 'm', 1.0,
       'Length of the periodic channel (sand section plus the fixed bed that closes it).',
       0.05, 1000.0),
    _p('pipeline.sand_upstream', 'm', 0.3,
       'Length of the sand bed upstream of the pipe centre.', 0.01, 1000.0),
    _p('pipeline.sand_downstream', 'm', 0.5,
       'Length of the sand bed downstream of the pipe centre (the lee-wake scour).',
       0.01, 1000.0),
    _p('pipeline.bed_depth', 'm', 0.1, 'Depth of the sand layer.', 0.01, 100.0),
    _p('pipeline.ramp_time', 's', 1.0,
       'The current ramps linearly from rest to its value over this time.', 0.0, 1000.0),
    _p('pipeline.onset', '-', 'sumer2001',
       'Onset of scour below the pipe, which the lattice cannot resolve (the seepage gradient '
       'at the contact of a cylinder with the bed is singular): sumer2001 opens a tunnel '
       'under the pipe once the mean current exceeds the critical velocity of Sumer, '
       'Truelsen, Sichmann & Fredsoe (2001) for its embedment; none leaves the onset to the '
       'resolved flow and piping.', choices=('sumer2001', 'none')),
    _p('pipeline.onset_depth', 'm', 0.015,
       'Depth of the tunnel the onset opens: the sand within this distance of the underside '
       'of the pipe is piped away. A length, not a number of rows, so that every resolution '
       'starts from the same tunnel (0.015 m = 0.3 D: 3 rows at D/dx = 10, the fewest through '
       'which the model carries a gap flow; one row carries none). Where it is under 3 '
       'spacings, 3 spacings are opened.', 1e-4, 10.0),
    _p('pipeline.approach', '-', 'log_law',
       'Approach flow of the current: log_law relaxes the water over the fixed bed across the '
       'periodic seam towards the shape of the log law of a rough bed (k_s = 2.5 d), keeping '
       'its momentum, as the turbulence of a developed flume flow does before the pipe; none '
       'lets the channel feed the pipe its '
       'own wake (the 1-m channel carries the near-bed deficit round, 0.12 m/s at 1 cm above '
       'the bed 4 D upstream by 5 s, where the log law gives 0.23).',
       choices=('log_law', 'none')),
    _p('pipeline.approach_time', 's', 0.02,
       'Relaxation time of the approach flow towards the log law in the middle of the zone '
       '(tapered to no relaxation at its ends).', 1.0e-4, 10.0),
    _p('pipeline.drive_time', 's', 0.1,
       'Response time of the body force that holds the mean current at its value (a '
       'proportional-integral control of the driving pressure gradient of the channel).',
       1.0e-3, 100.0),
    # --- ROS 2 node (isph_twin.ros.node): pacing, outputs, input handling
    _p('node.pacing', '-', 'realtime',
       'How far the solver may run ahead: realtime (simulated time follows the input time '
       'axis and, after the newest sample, the clock, with the forcing held), input (no further '
       'than the newest input stamp), free (as fast as it can, forcing held).',
       choices=('realtime', 'input', 'free')),
    _p('node.lag_warn', 's', 1.0,
       'Diagnostics turn WARN when the model lags the input clock (realtime pacing) or the '
       'newest input (other pacings) by more than this.', 0.0, 1.0e6),
    _p('node.input_timeout', 's', 5.0,
       'Diagnostics turn WARN when the driving input is older than this (its last value is '
       'held); 0 never warns.', 0.0, 1.0e6),
    _p('node.scour_rate', 'Hz', 20.0,
       'Most scour_depth (and scour_depth_stamped) messages per wall-clock second.',
       0.01, 1000.0),
    _p('node.load_rate', 'Hz', 5.0,
       'Most seawall_load, piping_safety_factor and probe_pressure_<k> messages per '
       'wall-clock second; 0 switches these topics off.', 0.0, 1000.0),
    _p('node.bed_profile_rate', 'Hz', 5.0,
       'Most bed_profile clouds per wall-clock second; 0 switches the topic off.', 0.0, 100.0),
    _p('node.particles_rate', 'Hz', 2.0,
       'Most particles clouds per wall-clock second; 0 switches the topic off.', 0.0, 100.0),
    _p('node.particles_decimation', '-', 1,
       'Publish every N-th particle in the particles cloud.', 1, 1000000),
    _p('node.max_cloud_rate', 'MB/s', 20.0,
       'Safety limit: a rate or decimation change that would make the particles cloud exceed '
       'this bandwidth is refused.', 0.1, 10000.0),
    _p('node.diagnostics_rate', 'Hz', 1.0, 'Diagnostics messages per wall-clock second.',
       0.1, 100.0),
    _p('node.frame_id', '-', 'isph_twin',
       'Frame of every output (x along the model, y = 0, z up from the model datum); inputs '
       'must carry it or an empty frame_id.'),
    _p('node.input_queue', 'messages', 10,
       'History depth of the water_level and inflow subscriptions (best effort).', 1, 10000),
    _p('node.forcing_backlog', 'samples', 10000,
       'Most input samples kept for interpolation while the model lags; beyond it the oldest '
       'are dropped (only the newest forcing matters).', 2, 1000000),
    _p('node.max_future_stamp', 's', 10.0,
       'Inputs stamped more than this ahead of the node clock are rejected (a stamp far in the '
       'future would block every later sample as going backwards); 0 accepts any.',
       0.0, 1.0e9),
    _p('node.warn_throttle', 's', 5.0,
       'Least wall-clock time between two warnings of one kind (rejected input, lag).',
       0.0, 3600.0),
    # --- fault supervision of the node's solver (isph_twin.twin.supervisor; read-only in the node)
    _p('supervisor.enabled', '-', True,
       'Step the node through the supervisor: a bad step (non-finite state, particles out of '
       'bounds, PPE not converged, CFL violation, an exception) is rolled back to the last '
       'good snapshot and retried with a reduced time step.'),
    _p('supervisor.max_retries', '-', 3,
       'Failed retries in a row before the node stops stepping (ERROR; the last good outputs '
       'stay latched until ~/reset).', 0, 1000),
    _p('supervisor.dt_factor', '-', 0.5,
       'Time-step reduction per fault (dt_max and cfl, or a fixed dt, times this).',
       0.01, 0.99),
    _p('supervisor.keep_every', 'steps', 1,
       'Good steps between in-memory snapshots (the rollback target).', 1, 100000),
    _p('supervisor.restore_after', 'steps', 20,
       'Good steps per level of time-step restoration after a fault.', 1, 1000000),
    _p('supervisor.cfl_limit', '-', 1.0,
       'Post-step Courant number max|v| dt / h that counts as a fault.', 0.01, 100.0),
    _p('supervisor.speed_factor', '-', 4.0,
       'A moving particle faster than this times the free-fall speed over the height of the '
       'domain counts as a diverged step (the adaptive step shrinks with the speed, so the '
       'Courant test alone lets a blowing-up flow step on ever more slowly).', 1.0, 1.0e6),
    _p('supervisor.ppe_factor', '-', 10.0,
       'A PPE residual above this times solver.ppe_tol counts as non-convergence.',
       1.0, 1.0e12),
    # --- checkpoints of the node and of offline runs (isph_twin.twin.checkpoint; read-only)
    _p('checkpoint.dir', '-', '',
       'Folder for periodic checkpoints (checkpoint_NNNNNN.npz) and the one written at '
       'shutdown; empty: none. Nothing is written outside it.'),
    _p('checkpoint.every', 's', 60.0,
       'Wall-clock time between periodic checkpoints (taken only while the supervisor is OK); '
       '0: only at shutdown.', 0.0, 1.0e7),
    _p('checkpoint.keep', '-', 3, 'Newest checkpoint files kept in checkpoint.dir.', 1, 10000),
    _p('checkpoint.on_exit', '-', True, 'Write a checkpoint when the node or run stops.'),
    _p('checkpoint.resume', '-', '',
       'Start from this checkpoint file, or from the newest checkpoint in this folder; empty: '
       'from the initial state.'),
    # --- Rerun views (isph_twin.io.rerun_view)
    _p('rerun.file', '-', '',
       'Write a Rerun recording (.rrd) of the run to this path; empty: none.'),
    _p('rerun.connect', '-', '',
       'Stream to a running Rerun viewer at this URL (e.g. rerun+http://127.0.0.1:9876/proxy); '
       'empty: none. Only loopback hosts unless rerun.allow_remote.'),
    _p('rerun.allow_remote', '-', False,
       'Allow rerun.connect to name a host that is not 127.0.0.1, ::1 or localhost.'),
    _p('rerun.fps', '1/s', 10.0,
       'Particle frames logged per second of simulated time (0: every frame offered).',
       0.0, 1.0e4),
    _p('rerun.scalar_fps', '1/s', 0.0,
       'Scalar samples (scour depth, forcing, solver figures) logged per second of simulated '
       'time outside particle frames (0: every sample offered).', 0.0, 1.0e6),
    _p('rerun.color_by', '-', 'kind', 'Particle colours: by kind, or a colour map of speed, '
       'pressure or hydraulic head P/(rho0 g) + z (water and the pore water of the sand: the '
       'seepage; on the range of each frame) (walls and rock keep their kind colour).',
       choices=('kind', 'speed', 'pressure', 'head')),
    _p('rerun.speed_max', 'm/s', 0.0,
       "Top of the speed colour map; 0 takes each frame's maximum.", 0.0, 1.0e3),
    _p('rerun.pressure_max', 'Pa', 0.0,
       "Top of the pressure colour map; 0 takes each frame's maximum.", 0.0, 1.0e9),
    _p('rerun.queue_size', 'frames', 4,
       'Frames waiting for the logging thread at most; a frame that finds the queue full is '
       'dropped and counted, so logging never stalls the solver.', 1, 1000),
    # --- MCAP recording (isph_twin.io.record; rosbag2 Jazzy bag folder)
    _p('record.dir', '-', '',
       'Record the inputs and outputs (diagnostics included) into a rosbag2 MCAP bag in this '
       'folder; empty: no recording. Nothing is written outside it.'),
    _p('record.compression', '-', 'zstd', 'Chunk compression of the MCAP files.',
       choices=('zstd', 'lz4', 'none')),
    _p('record.chunk_size', 'bytes', 1048576,
       'A chunk is compressed and written to the file when it grows past this size.',
       1024, 1073741824),
    _p('record.chunk_interval', 's', 10.0,
       'A chunk is also written when it has been open this long (message time), so a crash '
       'loses at most this much; 0: by size only.', 0.0, 1.0e6),
    _p('record.split_size_mb', 'MB', 0.0,
       'Start a new .mcap file of the bag when the current one reaches this size; 0: never.',
       0.0, 1.0e6),
    _p('record.split_duration', 's', 0.0,
       'Start a new .mcap file when the current one spans this much message time; 0: never.',
       0.0, 1.0e9),
]}


def defaults():
    """Flat dict of every parameter at its default."""
    return {n: p.default for n, p in PARAMS.items()}


MAX_DEPTH = 8            # parameter names have at most three parts
MAX_ENTRIES = 10000      # far more than PARAMS; a bound against YAML alias bombs


def flatten(tree, prefix='', _count=None):
    """Nested dict -> dotted names. ValueError for a section that is not a mapping, nesting
    deeper than MAX_DEPTH or more than MAX_ENTRIES entries (YAML aliases can make a small file
    describe a huge or cyclic tree)."""
    if not isinstance(tree, dict):
        raise ValueError(f'{prefix.rstrip(".") or "ros__parameters"}: expected a mapping of '
                         f'parameters, got {type(tree).__name__}')
    if prefix.count('.') >= MAX_DEPTH:
        raise ValueError(f'{prefix.rstrip(".")}: nested more than {MAX_DEPTH} levels deep')
    count = [0] if _count is None else _count
    out = {}
    for k, v in tree.items():
        count[0] += 1
        if count[0] > MAX_ENTRIES:
            raise ValueError(f'more than {MAX_ENTRIES} entries')
        name = f'{prefix}{k}'
        if isinstance(v, dict):
            out.update(flatten(v, name + '.', count))
        else:
            out[name] = v
    return out


def nest(flat):
    """Dotted names -> nested dict."""
    out = {}
    for name, v in flat.items():
        node = out
        parts = name.split('.')
        for part in parts[:-1]:
            node = node.setdefault(part, {})
        node[parts[-1]] = v
    return out


# parameters that were replaced, and what replaced them (named in the error for the old name)
REPLACED = {
    'pipeline.onset_rows': 'pipeline.onset_depth, a length in m (the old rows times solver.dx; '
                           '0.015 = 3 rows at the shipped dx of 0.005 m)',
}


def validate(values):
    """Validate a flat dict against the declarations; unknown names are an error (naming
    the replacement of a parameter that was replaced, :data:`REPLACED`)."""
    out = {}
    for name, v in values.items():
        if name not in PARAMS:
            if name in REPLACED:
                raise ValueError(f'parameter {name!r} was replaced by {REPLACED[name]}')
            raise ValueError(f'unknown parameter {name!r}')
        out[name] = PARAMS[name].validate(v)
    return out


class Section:
    """The parameters of one prefix of a flat configuration as read-only attributes:
    ``Section(cfg, 'solver').dx`` is ``cfg['solver.dx']``, validated against its declaration
    (the declared default where ``cfg`` lacks it). The numerics read their parameters this way,
    typed and by name, never by dotted key (:func:`model_config`)."""

    __slots__ = ('_prefix', '_values')

    def __init__(self, cfg, prefix):
        names = [n for n in PARAMS if n.startswith(prefix + '.')]
        if not names:
            raise KeyError(f'no parameters are declared under {prefix!r}')
        values = {}
        for n in names:
            p = PARAMS[n]
            values[n[len(prefix) + 1:]] = p.validate(cfg[n]) if n in cfg else p.default
        object.__setattr__(self, '_prefix', prefix)
        object.__setattr__(self, '_values', values)

    def __getattr__(self, name):
        if name.startswith('_'):
            raise AttributeError(name)
        try:
            return self._values[name]
        except KeyError:
            raise AttributeError(f'{self._prefix}.{name} is not a declared parameter') \
                from None

    def __setattr__(self, name, value):
        raise AttributeError(f'{self._prefix}.{name}: configuration sections are read-only')

    def __getstate__(self):
        return (self._prefix, self._values)

    def __setstate__(self, state):
        object.__setattr__(self, '_prefix', state[0])
        object.__setattr__(self, '_values', dict(state[1]))

    def __eq__(self, other):
        return isinstance(other, Section) and (self._prefix, self._values) == \
            (other._prefix, other._values)

    def __repr__(self):
        return f'Section({self._prefix!r}, {self._values!r})'


@dataclass(frozen=True)
class ModelConfig:
    """What a model needs from the configuration, typed: ``solver``, ``porous`` and ``sand``
    sections (:class:`Section`)."""

    solver: Section
    porous: Section
    sand: Section


def model_config(cfg):
    """The :class:`ModelConfig` of a flat configuration (validated; defaults where absent)."""
    return ModelConfig(Section(cfg, 'solver'), Section(cfg, 'porous'), Section(cfg, 'sand'))


NODE_NAME = 'isph_twin'


class _Loader(yaml.SafeLoader):
    """YAML 1.1 loader that also reads ``1e-4`` (no dot) as a float, as ROS 2's parser does."""


_Loader.add_implicit_resolver(
    'tag:yaml.org,2002:float',
    re.compile(r'^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$'),
    list('-+0123456789'))


def load_config(path):
    """Read a ``ros__parameters`` YAML file and return the validated flat dict (defaults filled).

    Accepts the node-name key (``isph_twin``) or the wildcard ``/**``.
    """
    with open(path, 'r', encoding='utf-8') as f:
        try:
            doc = yaml.load(f, Loader=_Loader)
        except yaml.YAMLError as e:
            raise ValueError(f'{path}: not valid YAML: {e}') from None
    if not isinstance(doc, dict):
        raise ValueError(f'{path}: expected a mapping with {NODE_NAME}: ros__parameters:')
    section = None
    for key in (NODE_NAME, '/' + NODE_NAME, '/**'):
        if key in doc:
            section = doc[key]
            break
    if not isinstance(section, dict) or 'ros__parameters' not in section:
        raise ValueError(f'{path}: expected {NODE_NAME}: ros__parameters: at the top level')
    values = defaults()
    try:
        values.update(validate(flatten(section['ros__parameters'] or {})))
    except ValueError as e:
        raise ValueError(f'{path}: {e}') from None
    return values


def dump_config(values, path=None):
    """Write the given flat values as a ``ros__parameters`` YAML document."""
    text = yaml.safe_dump({NODE_NAME: {'ros__parameters': nest(values)}}, sort_keys=False)
    if path is not None:
        with open(path, 'w', encoding='utf-8') as f:
            f.write(text)
    return text


def default_config_path(case):
    """The config file shipped for ``case``, or None: config/CASE.yaml of the source tree (when
    run from a checkout), else share/isph_twin/config/CASE.yaml of the installed package (ament
    index, then sys.prefix)."""
    fname = f'{case}.yaml'
    pkg = os.path.dirname(os.path.abspath(__file__))
    src = os.path.dirname(pkg)
    candidates = []
    if os.path.isfile(os.path.join(src, 'package.xml')) and os.path.isfile(
            os.path.join(src, 'setup.py')):
        candidates.append(os.path.join(src, 'config', fname))
    try:
        from ament_index_python.packages import get_package_share_directory
        candidates.append(os.path.join(get_package_share_directory('isph_twin'), 'config',
                                       fname))
    except Exception:   # not installed with ament, no AMENT_PREFIX_PATH, no ament_index
        pass
    candidates.append(os.path.join(sys.prefix, 'share', 'isph_twin', 'config', fname))
    for c in candidates:
        if os.path.isfile(c):
            return c
    return None
