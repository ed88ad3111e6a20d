"""The HTTP side of the server: the access token, Host/Origin rules, request and connection limits,
the back-off on wrong tokens, the static files."""
