"""Checking the clinic's synchronisation: device clocks set wrong, and every device's copy of the
patients compared with the clinic database's.

Used by the clinic tests (``tests/sessions/clinic/``) and the clinic benchmark
(``benchmarks/clinic.py``): after everyone synced, no field of any patient may differ
between a device and the clinic, whatever the devices' clocks said.
"""

from __future__ import annotations

from datetime import datetime, timedelta
from typing import Any, Protocol

from sessions.models import Subject
from sessions.storage.shared_tables import SUBJECT_FIELDS
from sessions.storage.values import utc_now


class SkewedClock:
    """A device's clock: the real one moved by ``skew`` (which may be changed while it runs)."""

    def __init__(self, skew: timedelta = timedelta(0)) -> None:
        self.skew = skew

    def __call__(self) -> datetime:
        return utc_now() + self.skew


Copy = dict[str, dict[str, Any]]
"""A store's patients: by uuid, their shared fields by name."""


class _ListsSubjects(Protocol):
    def list_subjects(self, *, limit: int = 100, offset: int = 0, search: str | None = None) -> list[Subject]: ...


def patient_copy(queries: _ListsSubjects) -> Copy:
    """Every patient a store holds (any store's history queries), with its shared fields."""
    out: Copy = {}
    offset = 0
    while page := queries.list_subjects(limit=100, offset=offset):
        for subject in page:
            record = subject.to_dict()
            out[str(record["uuid"])] = {f: record[f] for f in SUBJECT_FIELDS}
        offset += len(page)
    return out


def divergent_fields(devices: list[Copy], clinic: Copy) -> list[tuple[int, str, str]]:
    """``(device index, patient uuid, field)`` for every field a device holds otherwise than the clinic.

    A patient missing on either side counts each of its fields.
    """
    out = []
    for index, copy in enumerate(devices):
        for uuid in sorted(copy.keys() | clinic.keys()):
            mine, theirs = copy.get(uuid), clinic.get(uuid)
            for field in SUBJECT_FIELDS:
                if mine is None or theirs is None or mine[field] != theirs[field]:
                    out.append((index, uuid, field))
    return out
