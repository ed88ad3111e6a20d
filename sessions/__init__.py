"""Clinical sessions on SQLite: subjects, full-rate recording, history and export.

Start with :class:`SessionStore` (the one writer, opened on a path), create a subject
and a session, hand the loop's queues to a :class:`Recorder`, and read back with the
store's query methods or a :class:`SessionReader`.
"""

from sessions.errors import (
    DuplicateSubjectError,
    InvalidValueError,
    NotFoundError,
    SchemaError,
    StoreError,
    SubjectHasSessionsError,
)
from sessions.models import EventRecord, SampleColumns, SessionInfo, SessionSummary, Subject
from sessions.paths import default_db_path
from sessions.reader import SessionReader
from sessions.recorder import Recorder, RecorderStats
from sessions.store import SessionStore

__all__ = [
    "DuplicateSubjectError",
    "EventRecord",
    "InvalidValueError",
    "NotFoundError",
    "Recorder",
    "RecorderStats",
    "SampleColumns",
    "SchemaError",
    "SessionInfo",
    "SessionReader",
    "SessionStore",
    "SessionSummary",
    "StoreError",
    "Subject",
    "SubjectHasSessionsError",
    "default_db_path",
]
