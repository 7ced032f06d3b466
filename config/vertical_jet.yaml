# Plane vertical jet on a sand bed (Akashi & Saito 1980; seed section 3.2), at the seed's
# resolution: particle spacing 1 cm, dt = 1 ms, no-slip walls, u0 = 0.74 m/s, h/B = 5.
# B = 0.1 m gives 10 particles across the jet (fewer do not resolve its core); the tank is
# 20 B wide so the wall jets over the bed decay before the side walls, which are overflow
# weirs at the water depth (outflow: the level stays steady). About 23,300 particles.
# The seed-size run (about 114,000 particles) is config/vertical_jet_seed.yaml.
isph_twin:
  ros__parameters:
    case: vertical_jet
    duration: 15.0          # [s] the seed compares the scour profile at t = 15 s
    output_interval: 0.25   # [s]
    solver:
      dx: 0.01              # [m]
      dt: 0.001             # [s] fixed, as the seed
    sand:
      # [m] of the maximum depth at 15 s: 2 / 2.5 / 2 cm at dx = 2 / 1.25 / 1 cm, resolved to
      # about a grain (README, the standard jet's resolution table)
      resolution_error: 0.01
    vertical_jet:
      nozzle_width: 0.1     # [m] B
      velocity: 0.74        # [m/s] u0
      height_ratio: 5.0     # h/B
      tank_width: 2.0       # [m]
      bed_depth: 0.3        # [m]
      water_depth: 0.8      # [m] above the bed
