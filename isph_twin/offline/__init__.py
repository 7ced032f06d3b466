"""Offline runs: the runner (:mod:`.runner`), what ``isph-twin run`` adds around it
(:mod:`.run_outputs`: bag forcing, signal stop) and the benchmark (:mod:`.bench`). The sinks it
records into are :mod:`isph_twin.io.sinks`. Imports io/, twin/, cases/ and core/, never ros/."""
