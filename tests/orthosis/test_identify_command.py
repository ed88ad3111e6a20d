"""``orthosis identify`` on sessions recorded into a real SQLite file."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import pytest

from control_core.controllers import controller_preset
from control_core.identification import rows_from_simulation
from control_core.pendulum import PendulumProtocol, PendulumSimConfig, phases_from_flags, simulate_pendulum
from control_core.simulate import simulate
from control_core.subject import subject_preset
from control_core.trajectories import FadeIn, Sine
from orthosis.cli import main
from sessions.status import SessionStatus
from sessions.store import SessionStore

SUBJECT_A = subject_preset("A")


def record(db: Path, rows: list[tuple[Any, ...]], config: dict[str, Any], status: SessionStatus) -> int:
    """A finished session holding ``rows``, as the recorder would leave it."""
    with SessionStore(db) as store:
        session_id = store.create_session(None, config, backend="sim")
        store.append_samples(session_id, rows)
        store.finish_session(session_id, status, str(status))
    return session_id


@pytest.fixture(scope="module")
def pendulum_db(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, int]:
    db = tmp_path_factory.mktemp("db") / "clinic.sqlite3"
    protocol = PendulumProtocol(trials=3)
    rec = simulate_pendulum(protocol, PendulumSimConfig(plant=SUBJECT_A.plant()))
    config = {"subject": SUBJECT_A.to_dict(), "pendulum": protocol.to_dict(), "trajectory_kind": "pendulum"}
    return db, record(db, rec.rows(), config, SessionStatus.COMPLETED)


def test_identify_a_recorded_pendulum_session(
    pendulum_db: tuple[Path, int], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    db, session_id = pendulum_db
    figure = tmp_path / "fit.png"
    assert main(["identify", str(session_id), "--db", str(db), "--out", str(figure)]) == 0
    out = capsys.readouterr().out
    assert "3 pendulum trial(s)" in out and out.count("R2 1.4") == 3
    assert "scale: known-torque segment" in out
    assert figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and figure.stat().st_size > 20_000
    assert main(["identify", str(session_id), "--db", str(db), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    params = data["identification"]["params"]
    truth = SUBJECT_A.plant().paper_symbols()
    for name in ("J", "tau_g", "B", "K"):
        assert params[name] == pytest.approx(truth[name], rel=0.01), name
    assert params["q_r"] == pytest.approx(truth["q_r"], abs=0.005)
    assert [ix["r2"] for ix in data["indices"]] == pytest.approx([1.40] * 3, abs=0.01)


def test_the_phase_bits_survive_the_store(pendulum_db: tuple[Path, int]) -> None:
    db, session_id = pendulum_db
    with SessionStore(db, create=False) as store:
        samples = store.queries.get_samples_window(session_id, -math.inf, math.inf)
    phases = phases_from_flags(samples["flags"])
    assert set(phases.tolist()) == {1, 2, 3, 4}


def test_anthropometric_scale_and_trial_selection(
    pendulum_db: tuple[Path, int], capsys: pytest.CaptureFixture[str]
) -> None:
    db, session_id = pendulum_db
    args = ["identify", str(session_id), "--db", str(db), "--json", "--scale", "anthropometric", "--trial", "2"]
    assert main(args) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["identification"]["scale_source"] == "anthropometric J"
    assert data["identification"]["params"]["J"] == SUBJECT_A.plant().inertia_kgm2
    assert len(data["indices"]) == 1
    assert main(["identify", str(session_id), "--db", str(db), "--trial", "9"]) == 2
    assert "no trial 9" in capsys.readouterr().err


def test_an_estopped_session_is_refused_with_its_reason(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    db = tmp_path / "clinic.sqlite3"
    rec = simulate_pendulum(PendulumProtocol(trials=2), PendulumSimConfig(plant=SUBJECT_A.plant(), estop_at_s=3.0))
    session_id = record(db, rec.rows(), {"subject": SUBJECT_A.to_dict()}, SessionStatus.STOPPED)
    assert main(["identify", str(session_id), "--db", str(db)]) == 1
    err = capsys.readouterr().err
    assert "cannot identify: the release segment of trial 1 was aborted by a safe stop" in err


def test_identify_a_recorded_tracking_session(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    db = tmp_path / "clinic.sqlite3"
    plant = subject_preset("B").plant()
    traj = FadeIn(Sine(centre_rad=-0.8, amplitude_rad=0.5, period_s=1.5, duration_s=8.0), start_angle_rad=-0.8)
    rows = rows_from_simulation(simulate(plant, controller_preset("pid"), traj))
    session_id = record(db, rows, {"subject": subject_preset("B").to_dict()}, SessionStatus.COMPLETED)
    assert main(["identify", str(session_id), "--db", str(db), "--tracking", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["identification"]["scale_source"] == "tracking session"
    # The angles come back from the store as float32: the model is as accurate as in memory.
    params = data["identification"]["params"]
    for name, value in plant.paper_symbols().items():
        if name != "q_r":
            assert params[name] == pytest.approx(value, rel=0.03), name
    assert data["identification"]["vaf_percent"] > 99.9


def test_missing_database_or_session(
    pendulum_db: tuple[Path, int], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    db, _ = pendulum_db
    assert main(["identify", "1", "--db", str(tmp_path / "none.sqlite3")]) == 2
    assert "no database" in capsys.readouterr().err
    assert main(["identify", "999", "--db", str(db)]) == 2
    assert "999" in capsys.readouterr().err
