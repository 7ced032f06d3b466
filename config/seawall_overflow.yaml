# Overflow of a seawall onto a sand ground, lab scale (1:30 of config/seawall_overflow_field.yaml
# under Froude scaling: lengths / 30, times and velocities / sqrt(30) = 5.48).
# Crest 0.2 m above the landward ground; a sea-side level of 0.26 m gives h1 = 6 cm over the
# crest and, by Honma's complete-overflow formula, q = 0.35 h1 sqrt(2 g h1) = 0.0228 m^2/s.
# The nappe falls 0.2 m onto the ground and scours the landward toe.
isph_twin:
  ros__parameters:
    case: seawall_overflow
    duration: 6.0           # [s]
    output_interval: 0.1    # [s]
    solver:
      dx: 0.01              # [m]
      dt: 0.0               # adaptive
      dt_max: 0.002
    seawall:
      forcing: water_level
      crest_height: 0.2     # [m]
      crest_width: 0.1      # [m]
      land_length: 1.2      # [m]
      bed_depth: 0.12       # [m]
      water_level: 0.26     # [m] above the landward ground, when no input drives it
