# Twin configuration (the one the node runs on storm bags): the field-scale seawall at a
# spacing of 0.3 m and CFL 0.3, which keeps up with real time on 2 cores while water overflows
# (README, "Twin configurations"), and idles (skips compute) while the sea is below the crest.
# The sand is 3.6 m deep: in the 30-s Kamaishi window the scour can reach the bottom, and a
# maximum scour of 3.6 m then means "at least the whole modelled ground".
# Field scale: crest 6 m above the landward ground
# (of the order of the Kamaishi and Taro seawalls overtopped in 2011), 3 m crest, 36 m of
# landward ground 3.6 m deep. 30 times config/seawall_overflow.yaml in every length
# (Froude scaling: times and velocities x sqrt(30) = 5.48). Spacing 0.3 m.
# The grains keep the seed's sand (d = 0.84 mm): sediment is NOT Froude-scaled (that would
# need 25 mm grains), so the field run scours relatively more than the lab run.
isph_twin:
  ros__parameters:
    case: seawall_overflow
    duration: 600.0         # [s]
    output_interval: 0.5    # [s]
    idle_interval: 1.0      # [s]
    solver:
      dx: 0.3               # [m]
      dt: 0.0
      dt_max: 0.02
      cfl: 0.3              # (0.2 elsewhere; see README, "Twin configurations")
    sand:
      # [m] of the maximum scour depth at dx = 0.3 m: 3.3 / 2.8 / 2.7 m at dx = 0.3 / 0.2 /
      # 0.15 m on the Kamaishi window (2026-12-22, free-surface ramp), first-order
      # extrapolation of the two finest 2.4 m (README, "Converged answers")
      resolution_error: 0.9
    seawall:
      forcing: water_level
      crest_height: 6.0
      crest_width: 3.0
      land_length: 36.0
      bed_depth: 3.6
      water_level: 7.8      # [m] h1 = 1.8 m over the crest
      inflow_depth: 0.9
      ramp_time: 1.1        # [s] = 0.2 s x sqrt(30)
