"""A subject as stored in a session database, with its current model, for the simulations.

``orthosis simulate --subject-db DB --subject CODE`` and ``orthosis reproduce
--subject-db DB --subject CODE`` simulate the stored subject: its anthropometry and
its current overrides (an accepted identification's, when there is one), and say
where that model came from.
"""

from __future__ import annotations

from pathlib import Path

from control_core.subject import SubjectParams
from control_core.validation import ParameterError


def load_stored_subject(db: Path, code: str) -> tuple[SubjectParams, str]:
    """The stored subject ``code`` and its model's provenance.

    Raises:
        ParameterError: At ``--subject-db`` (no database, an old or newer file) or
            ``--subject`` (no such subject, or values that do not form a subject).
    """
    from sessions.control.launch import stored_subject
    from sessions.errors import NotFoundError, SchemaError
    from sessions.reader import SessionReader

    path = Path(db).expanduser()
    if not path.is_file():
        raise ParameterError("--subject-db", f"no database at {path}")
    try:
        with SessionReader(path) as reader:
            record = reader.get_subject_by_code(code)
            provenance = reader.current_model(record.id).provenance
    except SchemaError as exc:
        raise ParameterError("--subject-db", str(exc)) from None
    except NotFoundError:
        raise ParameterError("--subject", f"no subject {code!r} in {path}") from None
    try:
        subject = stored_subject(record)
    except (ParameterError, TypeError) as exc:
        raise ParameterError("--subject", f"subject {code!r} does not form a simulated leg: {exc}") from None
    return subject, provenance
