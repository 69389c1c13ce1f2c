"""Models of the HTTP API, split by direction: :mod:`api.schemas.requests` (what clients send)
and :mod:`api.schemas.responses` (what the service answers).

The vehicle and the battery are :class:`energy_model.vehicle.Vehicle` and
:class:`energy_model.vehicle.Battery` themselves, the network and the answer the planner's
:class:`planner.models.NetworkSpec` and :class:`planner.models.Answer`; units are in the field
names and ``soc`` is a fraction 0-1.
"""
