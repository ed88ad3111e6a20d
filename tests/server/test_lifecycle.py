"""The server as a process: settings, refusal of unsafe binds, SIGTERM during a session."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import httpx
import pytest

from server.settings import Settings, SettingsError, settings_from_env
from sessions.store import SessionStore
from testbed.servers import free_port
from tests.support import REPO_ROOT
from tests.support.runtime import STALL_TOLERANT_SAFETY

ROOT = REPO_ROOT


def _env(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("ORTHOSIS_")}
    env.update(extra)
    return env


def test_settings_from_environment(tmp_path: Path) -> None:
    env = {
        "ORTHOSIS_HOST": "0.0.0.0",
        "ORTHOSIS_PORT": "9001",
        "ORTHOSIS_DB": str(tmp_path / "x.sqlite3"),
        "ORTHOSIS_TOKEN": "abc",
        "ORTHOSIS_BACKEND": "can-emulated",
        "ORTHOSIS_VISER_PORT": "9002",
    }
    s = settings_from_env(env).check()
    assert (s.host, s.port, s.db_path, s.token, s.backend, s.viser_port) == (
        "0.0.0.0",
        9001,
        tmp_path / "x.sqlite3",
        "abc",
        "can-emulated",
        9002,
    )
    assert s.cors_origins == ()
    defaults = settings_from_env({"XDG_DATA_HOME": str(tmp_path)})
    assert defaults.host == "127.0.0.1" and defaults.backend == "sim" and defaults.token is None
    assert defaults.db_path == tmp_path / "orthosis" / "orthosis.sqlite3"
    with pytest.raises(SettingsError, match="needs a token"):
        Settings(host="0.0.0.0").check()
    with pytest.raises(SettingsError, match="backend"):
        Settings(backend="serial").check()


def test_cli_refuses_a_public_address_without_token(tmp_path: Path) -> None:
    cmd = [sys.executable, "-m", "orthosis", "serve", "--host", "0.0.0.0", "--db", str(tmp_path / "db.sqlite3")]
    done = subprocess.run(cmd, cwd=ROOT, env=_env(), capture_output=True, text=True, timeout=30)
    assert done.returncode == 2
    assert "needs a token" in done.stderr and "Traceback" not in done.stderr
    env = _env(ORTHOSIS_HOST="192.0.2.1")
    done = subprocess.run(cmd[:4], cwd=ROOT, env=env, capture_output=True, text=True, timeout=30)
    assert done.returncode == 2 and "needs a token" in done.stderr
    assert not (tmp_path / "db.sqlite3").exists()


@pytest.mark.parametrize(
    ("sig", "to_group"),
    [(signal.SIGTERM, False), (signal.SIGTERM, True), (signal.SIGINT, True)],
    ids=["sigterm-server", "sigterm-group", "sigint-group"],
)
def test_a_signal_during_a_session_closes_it_as_stopped(tmp_path: Path, sig: signal.Signals, to_group: bool) -> None:
    """The server alone, or its whole process group (Ctrl+C, a service manager's stop)."""
    db = tmp_path / "orthosis.sqlite3"
    port = free_port()
    cmd = [sys.executable, "-m", "orthosis", "serve", "--port", str(port), "--db", str(db), "--viser-port", "0"]
    cmd += ["--estop-port", "0"]
    proc = subprocess.Popen(
        cmd, cwd=ROOT, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True
    )
    try:
        url = f"http://127.0.0.1:{port}"
        deadline = time.monotonic() + 20
        while True:
            assert proc.poll() is None, proc.communicate()[0]
            try:
                if httpx.get(url + "/api/health", timeout=1).status_code == 200:
                    break
            except httpx.TransportError:
                pass
            assert time.monotonic() < deadline, "server did not start"
            time.sleep(0.1)
        with httpx.Client(base_url=url, timeout=10) as c:
            subject = c.post("/api/subjects", json={"code": "T01", "body_mass_kg": 70, "height_m": 1.75}).json()
            body = {
                "subject_id": subject["id"],
                "trajectory": {"kind": "sine", "duration_s": 60},
                "safety": STALL_TOLERANT_SAFETY,
            }
            session = c.post("/api/sessions", json=body).json()
            while (c.get("/api/status").json().get("t_s") or 0) < 0.5:
                time.sleep(0.05)
        if to_group:
            os.killpg(proc.pid, sig)
        else:
            proc.send_signal(sig)
        output, _ = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, output
    # One address to open, the page's: viser's own panel (its internal port) is not printed.
    assert f"orthosis: http://127.0.0.1:{port}/" in output
    assert "Websocket" not in output and "╭" not in output, output
    with SessionStore(db) as store:
        info = store.queries.get_session(session["id"])
        assert str(info.status) == "stopped", (info.status, info.reason, output)
        assert info.reason == "server shutdown"
        assert info.summary.n_samples > 400
        kinds = [str(e.kind) for e in store.queries.list_events(session["id"])]
        assert kinds[0] == "start" and kinds[-1] == "end" and "wind_down" in kinds


def test_can_backend_options_reach_the_driver_through_the_server(tmp_path: Path) -> None:
    """``--backend can`` with python-can options drives a motor on that bus.

    The motor is the emulated AK motor on a python-can ``virtual`` channel; virtual
    buses are only visible inside one process, so the server runs its loop in a thread
    here (``loop_in_process=False``), the same driver code the control process runs.
    """
    from control_core.actuators.can.emulator import AkMotorEmulator
    from control_core.plant import static_torque_nm
    from control_core.subject import SubjectParams
    from testbed.servers import ServerThread

    channel = f"orthosis-test-{uuid.uuid4().hex[:8]}"
    subject = SubjectParams(code="C01", body_mass_kg=70.0, height_m=1.75)
    # SCHED_FIFO just below the loop, as the can-emulated backend asks: a real motor does
    # not share the host's CPU, and a starved emulator would read as stale feedback.
    motor = AkMotorEmulator(subject.plant(), initial_angle_rad=-1.0, channel=channel, realtime_priority=49)
    # The emulated leg moves on the wall clock from start(): the wearer holds it at its
    # starting angle until the session has taken over, however long the server takes
    # to come up on a busy machine.
    motor.set_wearer_torque(static_torque_nm(subject.plant(), -1.0))
    motor.start()
    settings = Settings(
        db_path=tmp_path / "can.sqlite3",
        viewer=False,
        backend="can",
        loop_in_process=False,
        can_options=(("interface", "virtual"), ("channel", channel), ("motor_id", 1)),
    )
    try:
        with ServerThread(settings) as srv, httpx.Client(base_url=srv.url, timeout=10) as c:
            sid = c.post("/api/subjects", json={"code": "C01", "body_mass_kg": 70, "height_m": 1.75}).json()["id"]
            body = {
                "subject_id": sid,
                "trajectory": {"kind": "hold", "angle_rad": -0.9, "duration_s": 1.5},
                "safety": STALL_TOLERANT_SAFETY,
            }
            r = c.post("/api/sessions", json=body)
            assert r.status_code == 201, r.text
            session = r.json()
            motor.set_wearer_torque(0.0)
            assert session["backend"] == "can"
            deadline = time.monotonic() + 15
            while c.get("/api/status").json()["state"] in ("running", "stopping"):
                assert time.monotonic() < deadline
                time.sleep(0.1)
            done = c.get(f"/api/sessions/{session['id']}").json()
            assert done["status"] == "completed", (done.get("reason"), done)
            assert motor.frames_received > 1000
            assert not motor.motor_mode
    finally:
        motor.stop()


def test_can_options_from_the_environment_and_the_command_line() -> None:
    from orthosis.cli import build_parser
    from orthosis.commands.serve import settings_from_args

    env = {"ORTHOSIS_CAN_INTERFACE": "socketcan", "ORTHOSIS_CAN_CHANNEL": "can0", "ORTHOSIS_CAN_MOTOR_ID": "3"}
    base = settings_from_env(env)
    assert dict(base.can_options) == {"interface": "socketcan", "channel": "can0", "motor_id": 3}
    args = build_parser().parse_args(["serve", "--can-channel", "can1", "--motor-model", "AK70-10"])
    settings = settings_from_args(args, base)
    assert dict(settings.can_options) == {
        "interface": "socketcan",
        "channel": "can1",
        "motor_id": 3,
        "model": "AK70-10",
    }
    with pytest.raises(SettingsError, match="ORTHOSIS_CAN_BITRATE"):
        settings_from_env({"ORTHOSIS_CAN_BITRATE": "fast"})


def test_a_start_whose_motor_cannot_be_opened_is_kept_refused(tmp_path: Path) -> None:
    """The actuator fails before the loop exists (no such CAN interface): the row written
    for the start stays, closed ``refused`` with the reason, and nothing runs."""
    from testbed.servers import ServerThread

    settings = Settings(
        db_path=tmp_path / "no-motor.sqlite3",
        viewer=False,
        backend="can",
        loop_in_process=False,
        can_options=(("interface", "no-such-interface"), ("channel", "none"), ("motor_id", 1)),
    )
    with ServerThread(settings) as srv, httpx.Client(base_url=srv.url, timeout=10) as c:
        subject = c.post("/api/subjects", json={"code": "NM1", "body_mass_kg": 70, "height_m": 1.75}).json()
        body = {"subject_id": subject["id"], "trajectory": {"kind": "hold", "angle_rad": -1.0, "duration_s": 2}}
        r = c.post("/api/sessions", json=body)
        assert r.status_code == 409, r.text
        (kept,) = c.get("/api/sessions").json()["items"]
        assert kept["status"] == "refused" and kept["reason"].startswith("start refused"), kept
        assert "no-such-interface" in kept["reason"], kept
        assert c.get("/api/status").json()["state"] == "idle"
