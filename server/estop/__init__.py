"""The e-stop's own port: its listener and the process that runs it."""
