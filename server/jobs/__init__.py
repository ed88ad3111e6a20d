"""Work the server runs beside the sessions: identifications, PDF reports, population sweeps, bench procedures."""
