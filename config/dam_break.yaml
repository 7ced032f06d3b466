# Dam break (Martin & Moyce 1952, n^2 = 2; Koshizuka & Oka 1996): a water column a = 2.25 in
# (0.05715 m) wide and 2a high collapses into a dry tank 5a long. Recorded: the surge front
# x_f/a against T = t sqrt(2g/a), compared with the measured fronts (isph_twin/data/).
# Only values that differ from the defaults are set (`isph-twin params` lists all of them).
isph_twin:
  ros__parameters:
    case: dam_break
    duration: 0.3           # [s], T = t sqrt(2g/a) up to about 5.6 (impact on the far wall)
    output_interval: 0.01   # [s]
    solver:
      dx: 0.001905          # [m] = a/30
      sps_cs: 0.15          # Smagorinsky eddy viscosity (README: it brings Lobovsky's
                            # quasi-static wall pressures into the 15 % band at H/dx = 60)
