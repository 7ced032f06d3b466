"""Files in and out: rosbag2 MCAP bags (reading :mod:`.bagio`, writing :mod:`.record`,
recovery :mod:`.recover`), the storm bags built from shipped records (:mod:`.bags`), MCAP to
Rerun (:mod:`.mcap2rrd`), the Rerun views (:mod:`.rerun_view`), the run outputs as sinks
shared by the offline runner and the node (:mod:`.sinks`: MCAP, Rerun, the guard that keeps a
failing output from stopping the model) and the numpy <-> ROS message
conversions they and the node share (:mod:`.ros_conv`: message classes only, no node
machinery). Imports the twin ring and below, never ros/ or offline/."""
