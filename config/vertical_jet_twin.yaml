# Vertical jet, coarse "twin" configuration meant to keep up with real time on 2 cores:
# spacing 2.5 cm (4 particles across B = 0.1 m), adaptive time step at CFL 0.35, a 1 m tank
# (10 B: the wall jets reach the weirs, where config/vertical_jet.yaml's 2 m let them decay).
# Same physics as config/vertical_jet.yaml; coarser, so the velocity next to the bed is
# sampled further from it (see README, "Scour model"). Driven live by the `inflow` topic in
# the node. Real-time factor: README, "Twin configurations".
isph_twin:
  ros__parameters:
    case: vertical_jet
    duration: 15.0
    output_interval: 0.25
    solver:
      dx: 0.025             # [m]
      dt: 0.0               # adaptive
      dt_max: 0.012         # [s]
      cfl: 0.35             # (0.2 elsewhere; see README, "Twin configurations")
    vertical_jet:
      nozzle_width: 0.1
      velocity: 0.74
      height_ratio: 5.0
      tank_width: 1.0         # [m] 10 B (config/vertical_jet.yaml: 20 B)
      bed_depth: 0.15
      water_depth: 0.9
