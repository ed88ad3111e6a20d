"""The server as a process: settings, refusal of unsafe binds, SIGTERM during a session."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

from server.settings import Settings, SettingsError, settings_from_env
from server.testing import free_port
from sessions.store import SessionStore

ROOT = Path(__file__).resolve().parent.parent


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
    cmd = [sys.executable, "-m", "orthosis.cli", "serve", "--host", "0.0.0.0", "--db", str(tmp_path / "db.sqlite3")]
    done = subprocess.run(cmd, cwd=ROOT, env=_env(), capture_output=True, text=True, timeout=30)
    assert done.returncode == 2
    assert "needs a token" in done.stderr and "Traceback" not in done.stderr
    env = _env(ORTHOSIS_HOST="192.0.2.1")
    done = subprocess.run(cmd[:4], cwd=ROOT, env=env, capture_output=True, text=True, timeout=30)
    assert done.returncode == 2 and "needs a token" in done.stderr
    assert not (tmp_path / "db.sqlite3").exists()


def test_sigterm_during_a_session_closes_it_as_stopped(tmp_path: Path) -> None:
    db = tmp_path / "orthosis.sqlite3"
    port = free_port()
    cmd = [sys.executable, "-m", "orthosis.cli", "serve", "--port", str(port), "--db", str(db), "--viser-port", "0"]
    proc = subprocess.Popen(cmd, cwd=ROOT, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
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
            body = {"subject_id": subject["id"], "trajectory": {"kind": "sine", "duration_s": 60}}
            session = c.post("/api/sessions", json=body).json()
            while (c.get("/api/status").json().get("t_s") or 0) < 0.5:
                time.sleep(0.05)
        proc.send_signal(signal.SIGTERM)
        output, _ = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, output
    with SessionStore(db) as store:
        info = store.get_session(session["id"])
        assert str(info.status) == "stopped", (info.status, info.reason, output)
        assert info.reason == "server shutting down"
        assert info.summary.n_samples > 400
        kinds = [str(e.kind) for e in store.list_events(session["id"])]
        assert kinds[0] == "start" and kinds[-1] == "end"
