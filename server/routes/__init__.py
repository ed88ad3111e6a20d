"""One router per resource; every router but :mod:`server.routes.access` requires the token."""
