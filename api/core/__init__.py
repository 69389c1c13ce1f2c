"""Infrastructure of the HTTP service: settings, errors, conditional requests, the store."""
