# The ROS 2 node's default configuration (`isph-twin node` and `ros2 run isph_twin twin_node`
# load it when no --params-file is given): the vertical jet at the coarse twin settings of
# config/vertical_jet_twin.yaml (test/test_node_logic.py checks they agree). About 2,200
# particles. Driven live by the `inflow` topic (geometry_msgs/TwistStamped, linear.z < 0),
# plus the node's own settings. For the seawall, pass --params-file .../config/seawall_overflow_twin.yaml.
isph_twin:
  ros__parameters:
    case: vertical_jet
    duration: 15.0          # [s] (offline runs only; the node runs until stopped)
    output_interval: 0.25   # [s] (offline runs only)
    solver:
      dx: 0.025             # [m]
      dt: 0.0               # adaptive
      dt_max: 0.012         # [s]
      cfl: 0.35             # (0.2 elsewhere; see README, "Twin configurations")
    vertical_jet:
      nozzle_width: 0.1
      velocity: 0.74        # [m/s] until the first inflow sample arrives
      height_ratio: 5.0
      tank_width: 1.0         # [m] 10 B (config/vertical_jet.yaml: 20 B)
      bed_depth: 0.15
      water_depth: 0.9        # [m]
    node:
      pacing: realtime
      frame_id: isph_twin
      scour_rate: 20.0        # [Hz]
      bed_profile_rate: 5.0   # [Hz]
      particles_rate: 2.0     # [Hz]
      particles_decimation: 1
      diagnostics_rate: 1.0   # [Hz]
      lag_warn: 1.0           # [s]
      input_timeout: 5.0      # [s]
