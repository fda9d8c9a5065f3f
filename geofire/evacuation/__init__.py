"""Community evacuation with traffic: demand, departure behaviour, road capacities, the traffic
simulation against the fire (Eclipse SUMO) and the staged departure plan.

Modules: :mod:`~geofire.evacuation.departure` (departure-time curves),
:mod:`~geofire.evacuation.demand` (evacuees, households, zones, vehicles),
:mod:`~geofire.evacuation.network` (road capacities, the simulator's network, closing times),
:mod:`~geofire.evacuation.simulate` (one SUMO run: closures, re-routing, caught vehicles),
:mod:`~geofire.evacuation.staging` (simultaneous, staged and free-flow plans compared),
:mod:`~geofire.evacuation.output` (``evacuation.json``, GeoPackage layers, quicklook).
The model and its parameters are described in ``docs/evacuation.md``.
"""
