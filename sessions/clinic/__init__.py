"""The clinic's record in PostgreSQL: every device's sessions, shared patients, the review station.

Needs the optional ``clinic`` extra (psycopg 3); nothing here is imported by the default
install. Modules: :mod:`~sessions.clinic.connection` (libpq settings, redaction),
:mod:`~sessions.clinic.schema` (numbered migrations), :mod:`~sessions.clinic.reader`
(the history queries on PostgreSQL), :mod:`~sessions.clinic.replication` (what is
replicated and by which merge rule), :mod:`~sessions.clinic.upload` and
:mod:`~sessions.clinic.patients` (one item up, patients down),
:mod:`~sessions.clinic.uploader` (the background uploader of a device's server),
:mod:`~sessions.clinic.station` (the review station's store).
"""
