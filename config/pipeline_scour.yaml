# Scour below a pipeline on a sand bed in a steady current (Mao 1986, the measured S/D(t) in
# isph_twin/data/mao1986_pipeline_max_scour_depth.txt). Pipe D = 0.05 m resting on a flat bed of
# sand d = 0.36 mm, rho_s = 2650 kg/m^3 (Mao 1986); current 0.35 m/s depth-averaged, 0.23 m
# from the bed to a rigid lid (the sedFoam Mao case; Liang, Cheng & Li 2005; Mathieu et al.
# 2019). Periodic channel 1 m long, D/dx = 10. About 14,000 particles.
isph_twin:
  ros__parameters:
    case: pipeline_scour
    duration: 30.0          # [s] Mao's S/D approaches its plateau of 0.91 after about 36 s
    output_interval: 0.25   # [s]
    idle_speed: 0.0         # a current never idles
    solver:
      dx: 0.005             # [m] D/10
      dt: 0.0               # adaptive
      dt_max: 0.001         # [s]
      clamp_negative_pressure: false    # closed channel: no free surface
      shifting: 3.0         # closed water: at 2 a void opened over the sand's upstream end at
                            # D/dx = 20 and blew the run up at 6.6 s (README, "A void in the
                            # closed channel"); Skillen et al. 2013 give A in [1, 6]
    sand:
      grain_diameter: 3.6e-04   # [m] Mao 1986
      grain_density: 2650.0     # [kg/m^3] quartz
    pipeline:
      diameter: 0.05        # [m]
      velocity: 0.35        # [m/s]
      water_depth: 0.23     # [m]
      length: 1.0           # [m]
      sand_upstream: 0.3    # [m]
      sand_downstream: 0.5  # [m]
      bed_depth: 0.1        # [m]
      ramp_time: 1.0        # [s]
      onset: sumer2001      # scour breaks out once the current passes Sumer et al. 2001's U_cr
      onset_depth: 0.015    # [m] the tunnel that the onset opens under the pipe (0.3 D: 3 rows
                            # at D/dx = 10; a length, the same at every resolution)
