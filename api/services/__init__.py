"""The service layer between the HTTP routes (and the command line) and the library.

- :mod:`api.services.repository`: stored documents as the library's objects, cached per
  store revision (:class:`~api.services.repository.Repository`);
- :mod:`api.services.documents`: get, put, delete and list of any stored collection;
- :mod:`api.services.planning`: route queries (:func:`planner.plan`);
- :mod:`api.services.traces`: GNSS traces from JSON or uploaded files, and their checks;
- :mod:`api.services.estimates`: trip energy of a trace;
- :mod:`api.services.calibrations`: calibrations and the one JSON shape of their results;
- :mod:`api.services.observations`: per-edge consumption recorded on a stored network.

The functions here are synchronous and may take long: the routes run them off the event
loop. They raise :mod:`api.core.errors` for the HTTP outcome and let the library's own
exceptions through to the error handlers, or locate them with
:func:`api.core.errors.errors_at`.
"""
