"""The history queries on the clinic's PostgreSQL: :class:`ClinicReader`.

The queries are :class:`sessions.history.HistoryQueries`, the same as on a device's
SQLite; here they run on a read-only autocommit psycopg connection (``?`` parameters
become ``%s``). A connection lost (server restarted) is opened again once and the query
retried; a second failure raises :class:`ClinicUnavailableError`.
"""

from __future__ import annotations

from typing import Any

from control_core.actuators.profile import DeviceProfile
from sessions.clinic.connection import ClinicUnavailableError, connect, failure_text
from sessions.clinic.schema import check_pg_version
from sessions.errors import NotFoundError
from sessions.history import HistoryQueries
from sessions.models import SessionMetrics
from sessions.plant_models import IdentificationRecord, SubjectModel
from sessions.storage.clinical_reads import ClinicalReads
from sessions.storage.metrics import METRIC_COLUMNS, metrics_from_row, metrics_of
from sessions.storage.model_sql import IDENTIFICATION_COLUMNS, identification_from_row, model_from_row


class ClinicReader(HistoryQueries, ClinicalReads):
    """Read-only history of every device, from the clinic database.

    The clinic database holds every device's sessions with their progress measures,
    patients, protocols, session notes, and the patients' model versions and finished
    identifications of every device. A session sent without its measures (by a device
    older than them) has them computed from its samples.

    Args:
        conninfo: libpq connection string or URL.

    Raises:
        ClinicUnavailableError: The database cannot be reached.
        SchemaError: Its schema is not this software's.
    """

    SESSION_FROM = " FROM sessions AS s LEFT JOIN subjects AS subj ON subj.id = s.subject_id"
    DEVICE_ID = "s.device_id::text"
    SUBJECTS_SHOWN = "merged_into IS NULL"
    _LAST_EDIT = "(SELECT max(t.value->>0) FROM jsonb_each({alias}.field_times) AS t)"
    PROTOCOL_SELECT = (
        "SELECT p.id, p.name, subj.id, p.description, p.settings, p.created_at, "
        + _LAST_EDIT.format(alias="p")
        + ", p.uuid::text FROM protocols AS p LEFT JOIN subjects AS subj ON subj.uuid::text = p.subject_uuid"
        " WHERE NOT p.deleted"
    )
    PROTOCOL_ID = "p.id"
    PROTOCOL_SUBJECT = "subj.id"
    NOTES_SELECT = (
        "SELECT n.note, n.borg_cr10, n.pain_nrs, n.therapist_initials, "
        + _LAST_EDIT.format(alias="n")
        + " FROM session_notes AS n JOIN sessions AS s ON s.uuid = n.uuid WHERE s.id = ?"
    )

    def __init__(self, conninfo: str) -> None:
        super().__init__()
        self._conninfo = conninfo
        self._conn: Any = None
        self._open()
        try:
            check_pg_version(self._conn)
        except BaseException:
            self.close()
            raise

    def _open(self) -> None:
        self._conn = connect(self._conninfo, read_only=True, autocommit=True)

    def close(self) -> None:
        """Close the connection (safe to call twice)."""
        with self._lock:
            if self._conn is not None:
                self._conn.close()

    def _run(self, sql: str, params: tuple[Any, ...], one: bool) -> Any:
        import psycopg

        text = sql.replace("?", "%s")
        for attempt in (0, 1):
            try:
                if self._conn.closed:
                    self._open()
                cursor = self._conn.execute(text, params)
                return cursor.fetchone() if one else cursor.fetchall()
            except psycopg.OperationalError as exc:
                self._conn.close()
                if attempt:
                    raise ClinicUnavailableError(f"clinic database: {failure_text(exc, self._conninfo)}") from None
        raise AssertionError("unreachable")

    def _execute_all(self, sql: str, params: tuple[Any, ...]) -> list[tuple[Any, ...]]:
        return [tuple(r) for r in self._run(sql, params, one=False)]

    def _execute_one(self, sql: str, params: tuple[Any, ...]) -> tuple[Any, ...] | None:
        row = self._run(sql, params, one=True)
        return None if row is None else tuple(row)

    def device_profile(self, device_id: str | None = None) -> DeviceProfile:
        """A device's profile as it last sent it (the defaults when none, or no device given)."""
        if device_id is None:
            return DeviceProfile()
        row = self._one(
            "SELECT motor_model, firmware, motor_id, angle_offset_rad, direction, torque_scale, zeroed_at"
            " FROM device_profiles WHERE device_id::text = ?",
            (device_id,),
        )
        return DeviceProfile() if row is None else DeviceProfile(*row)

    def list_devices(self) -> list[dict[str, Any]]:
        """The devices that sent something: id, first and last contact, sessions."""
        rows = self._all(
            "SELECT d.device_id::text, d.first_seen, d.last_seen, d.software_version,"
            " (SELECT COUNT(*) FROM sessions AS s WHERE s.device_id = d.device_id)"
            " FROM devices AS d ORDER BY d.first_seen, d.device_id"
        )
        return [
            {
                "device_id": r[0],
                "first_seen": r[1].isoformat(),
                "last_seen": r[2].isoformat(),
                "software_version": r[3],
                "sessions": int(r[4]),
            }
            for r in rows
        ]

    def session_metrics(self, session_id: int) -> SessionMetrics:
        """A session's progress measures: those its device sent, else computed from its samples."""
        row = self._one(f"SELECT {METRIC_COLUMNS} FROM session_metrics WHERE session_id = ?", (session_id,))
        if row is not None:
            return metrics_from_row(row)
        self._period(session_id)
        return metrics_of(self.iter_chunks(session_id))

    _MODEL_SELECT = (
        "SELECT id, subject_id, row_number() OVER (ORDER BY created_at, id), plant_overrides, provenance,"
        " source_session_id, identification_id, created_at FROM subject_models WHERE subject_id = ?"
    )

    def subject_models(self, subject_id: int) -> list[SubjectModel]:
        """Every device's versions of a patient's model, oldest first, numbered by time (the last is current)."""
        self.get_subject(subject_id)
        rows = self._all(self._MODEL_SELECT + " ORDER BY created_at, id", (subject_id,))
        return [model_from_row(r) for r in rows]

    def current_model(self, subject_id: int) -> SubjectModel:
        """The newest version of a patient's model from any device. Raises :class:`NotFoundError`."""
        models = self.subject_models(subject_id)
        if not models:
            raise NotFoundError("model of subject", subject_id)
        return models[-1]

    def get_identification(self, identification_id: int) -> IdentificationRecord:
        """One identification a device sent. Raises :class:`NotFoundError`."""
        row = self._one(
            f"SELECT {IDENTIFICATION_COLUMNS} FROM identifications AS i WHERE i.id = ?", (identification_id,)
        )
        if row is None:
            raise NotFoundError("identification", identification_id)
        return identification_from_row(row)

    def list_identifications(
        self, *, session_id: int | None = None, subject_id: int | None = None
    ) -> list[IdentificationRecord]:
        """Finished identifications of a session or a patient from every device, oldest first."""
        column, value = ("i.session_id", session_id) if session_id is not None else ("i.subject_id", subject_id)
        rows = self._all(
            f"SELECT {IDENTIFICATION_COLUMNS} FROM identifications AS i WHERE {column} = ? ORDER BY i.created_at, i.id",
            (value,),
        )
        return [identification_from_row(r) for r in rows]
