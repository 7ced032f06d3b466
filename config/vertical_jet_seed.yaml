# Plane vertical jet at the size of the seed's reference run (113,766 particles there; 109,270
# here): the standard case (config/vertical_jet.yaml) scaled by 2.2 in every length
# at the same particle spacing (1 cm) and time step (1 ms), i.e. B = 0.22 m (22 particles
# across the jet), h/B = 5, u0 = 0.74 m/s. A long run (about an hour on 2 cores):
#   isph-twin run vertical_jet --config config/vertical_jet_seed.yaml --out out/jet_seed
isph_twin:
  ros__parameters:
    case: vertical_jet
    duration: 15.0
    output_interval: 0.5
    solver:
      dx: 0.01
      dt: 0.001
    vertical_jet:
      nozzle_width: 0.22
      velocity: 0.74
      height_ratio: 5.0
      tank_width: 4.4
      bed_depth: 0.66
      water_depth: 1.76
