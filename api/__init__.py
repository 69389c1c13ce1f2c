"""HTTP API and command line of evplan: thin layers over ``planner`` and ``energy_model``."""
