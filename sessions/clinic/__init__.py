"""The clinic's record in PostgreSQL: every device's sessions, shared patients, protocols and notes, the station.

Needs the optional ``clinic`` extra (psycopg 3) to connect; the default install imports
only the parts without psycopg (the merge declarations of ``lww`` and the device's copy
in ``cache`` and ``shared_cache``). Modules: :mod:`~sessions.clinic.connection` (libpq settings, redaction),
:mod:`~sessions.clinic.schema` (numbered migrations), :mod:`~sessions.clinic.reader`
(the history queries on PostgreSQL), :mod:`~sessions.clinic.replication` (what is
replicated and by which merge rule), :mod:`~sessions.clinic.upload` and
:mod:`~sessions.storage.lww` (one item up; the per-field merge of patients, protocols and
session notes), :mod:`~sessions.clinic.cache` and :mod:`~sessions.clinic.shared_cache`
(the device's copy of what it pulls down),
:mod:`~sessions.clinic.uploader` (the background uploader of a device's server),
:mod:`~sessions.clinic.station` (the review station's store).
"""
