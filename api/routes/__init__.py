"""Routers of the HTTP API, one module per resource (:mod:`api.app` includes them)."""
