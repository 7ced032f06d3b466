"""Storm ensembles: many ordinary offline runs (bag start shifts, level / inflow factors, sand
and resolution perturbations) on a Dask cluster, and their answer as a band.

The ring sits between the command line and the node: it imports offline, io, twin, cases and
params, and it is the only ring that imports Dask (``dask.distributed``, in
:mod:`isph_twin.ensemble.engine` only). :mod:`~isph_twin.ensemble.spec` reads and validates a
spec, :mod:`~isph_twin.ensemble.member` runs one member on a worker,
:mod:`~isph_twin.ensemble.aggregate` builds ``ensemble.json`` and the figures from the member
folders alone.
"""
