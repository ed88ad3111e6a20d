"""What each store does, by role: the owner every role, a read-only view none, the station its three.

And the shape the roles replaced stays gone: no store method that only refuses, no
``isinstance`` check on a store deciding what the server may do.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from sessions.clinic.station import STATION_REFUSAL, StationStore
from sessions.errors import ReadOnlyStoreError
from sessions.read_only import ReadOnlyStore
from sessions.store import SessionStore
from sessions.store_roles import ROLE_NAMES, StoreRoles
from tests.support import REPO_ROOT


def test_the_owner_fills_every_role(store: SessionStore) -> None:
    roles = StoreRoles.of_owner(store)
    assert roles.history is store
    assert all(getattr(roles, name) is store for name in ROLE_NAMES)


def test_a_read_only_view_fills_no_writing_role_and_says_why(tmp_path: Path) -> None:
    db = tmp_path / "orthosis.sqlite3"
    with SessionStore(db) as owner:
        subject = owner.create_subject("P1")
    with ReadOnlyStore(db) as history:
        roles = history.roles()
        assert roles.history.queries.get_subject(subject.id).code == "P1"
        for name in ROLE_NAMES:
            assert getattr(roles, name) is None
            with pytest.raises(ReadOnlyStoreError, match="read-only"):
                roles.need(getattr(roles, name), name)


def test_the_station_writes_patients_notes_and_protocols_and_names_the_device_for_the_rest(clinic_url: str) -> None:
    station = StationStore(clinic_url)
    try:
        roles = station.roles()
        assert roles.patients is station and roles.notes is station and roles.protocols is station
        subject = roles.patients.create_subject("ST-1")
        assert subject.code == "ST-1"
        saved = roles.protocols.create_protocol("Plan", {"trajectory": {"kind": "sine"}}, subject_id=subject.id)
        assert (saved.name, saved.subject_id) == ("Plan", subject.id)
        refused = {name: roles.why(name) for name in ROLE_NAMES if getattr(roles, name) is None}
        assert set(refused) == {"patient_removal", "identifications", "device_profile", "sessions"}
        assert refused["sessions"] == STATION_REFUSAL
        assert "identified on the device that recorded it" in refused["identifications"]
        with pytest.raises(ReadOnlyStoreError, match="changed on its device"):
            roles.need(roles.device_profile, "device_profile")
    finally:
        station.close()


def _functions(paths: list[Path]) -> list[tuple[Path, ast.FunctionDef]]:
    found = []
    for path in paths:
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.FunctionDef):
                found.append((path, node))
    return found


def _sources(*packages: str) -> list[Path]:
    return [p for package in packages for p in sorted((REPO_ROOT / package).rglob("*.py"))]


def test_no_store_method_only_refuses() -> None:
    """A role a store does not fill is absent from it, not a method that raises."""
    stubs = []
    for path, fn in _functions(_sources("sessions", "server")):
        body = [n for n in fn.body if not (isinstance(n, ast.Expr) and isinstance(n.value, ast.Constant))]
        if len(body) == 1 and isinstance(body[0], ast.Raise) and "ReadOnlyStoreError" in ast.unparse(body[0]):
            stubs.append(f"{path.relative_to(REPO_ROOT)}:{fn.lineno} {fn.name}")
        elif fn.args.vararg and fn.args.kwarg and len(body) == 1 and isinstance(body[0], ast.Raise | ast.Return):
            stubs.append(f"{path.relative_to(REPO_ROOT)}:{fn.lineno} {fn.name}(*args, **kwargs)")  # raise / return
    assert not stubs, "methods that only refuse:\n" + "\n".join(stubs)


def test_no_isinstance_check_on_a_store_decides_what_the_server_may_do() -> None:
    checks = []
    for path in _sources("server", "sessions"):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if not (isinstance(node, ast.Call) and ast.unparse(node.func) == "isinstance" and len(node.args) == 2):
                continue
            if ast.unparse(node.args[1]).endswith(("SessionStore", "ReadOnlyStore", "StationStore")):
                checks.append(f"{path.relative_to(REPO_ROOT)}:{node.lineno} {ast.unparse(node)}")
    assert not checks, "store type checks:\n" + "\n".join(checks)
