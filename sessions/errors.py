"""Errors of the sessions domain.

The store's: one base, :class:`StoreError`, then one class per thing a caller may want
to handle differently (a CLI shows the message; an HTTP layer maps them to 404 / 409 /
500). The device's (:mod:`sessions.control`): :class:`ConflictError` (a session runs, a
start was refused, the device is held) and :class:`UnavailableError` (nothing may run
here). A value out of its domain is the core's
:class:`~control_core.validation.ParameterError`, naming its field.
"""

from __future__ import annotations


class StoreError(Exception):
    """Base of every error the session store raises on purpose."""


class NotFoundError(StoreError, LookupError):
    """A subject, session or database file does not exist.

    Attributes:
        kind: What was looked up ("subject", "session", "database").
        key: The id, code or path that was not found.
    """

    def __init__(self, kind: str, key: object) -> None:
        super().__init__(f"no {kind} {key!r}")
        self.kind = kind
        self.key = key


class DuplicateSubjectError(StoreError, ValueError):
    """A subject with this code already exists (codes are unique, case-insensitive)."""

    def __init__(self, code: str) -> None:
        super().__init__(f"a subject with code {code!r} already exists")
        self.code = code


class SubjectHasSessionsError(StoreError):
    """A subject still has sessions and ``cascade=True`` was not given."""

    def __init__(self, subject_id: int, n_sessions: int) -> None:
        super().__init__(
            f"subject {subject_id} has {n_sessions} recorded session(s), which are kept: a subject with sessions "
            "is not deleted (the API's cascade=true deletes its sessions too)"
        )
        self.subject_id = subject_id
        self.n_sessions = n_sessions


class SchemaError(StoreError):
    """The database file was written by a newer version of this software."""


class NotWritableError(StoreError):
    """The database file (or its folder, or its file system) cannot be written by this process."""


class InvalidValueError(StoreError, ValueError):
    """An argument is out of its domain (empty subject code, negative mass...)."""


READ_ONLY_REFUSAL = "this server shows the history read-only; changes are made on the server that owns it"
"""Why a store opened read-only refuses every write."""


class ReadOnlyStoreError(StoreError):
    """A write was asked of a store that does not make it (read-only history, the clinic station): why."""

    def __init__(self, why: str = READ_ONLY_REFUSAL) -> None:
        super().__init__(why)


class ConflictError(Exception):
    """What was asked is valid but conflicts with the current state: a session runs, a start
    was refused (the reason), the device is held by something else (an HTTP layer answers 409)."""


class UnavailableError(Exception):
    """This cannot be done here at all (a read-only history, the clinic station): why (503)."""
