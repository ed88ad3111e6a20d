"""``orthosis sessions list | show | export`` and the default database path."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pytest

from control_core.contract import Event, EventKind
from orthosis import cli
from orthosis.commands import sessions as sessions_command
from sessions import SessionStore
from sessions.paths import default_db_path
from sessions.status import SessionStatus
from testbed.synthetic import sample_block


def main(argv: list[str]) -> int:
    """``orthosis sessions ARGV``."""
    return cli.main(["sessions", *argv])


@pytest.fixture
def db(tmp_path: Path) -> Path:
    path = tmp_path / "orthosis.sqlite3"
    with SessionStore(path) as store:
        subject = store.create_subject("S07")
        first = store.create_session(subject.id, {"controller": "PID"}, backend="sim", trajectory_kind="sine")
        store.append_samples(first, sample_block(0, 1234))
        store.append_events(first, [Event(EventKind.START, 0, 0.0, "start")])
        store.finish_session(first, SessionStatus.COMPLETED, "trajectory done")
        store.create_session(None, {"controller": "APSMC"})
    return path


def test_list_prints_a_table_newest_first(db: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--db", str(db), "list"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split()[:3] == ["id", "started", "subject"]
    assert lines[2].split()[0] == "2" and "running" in lines[2]
    assert lines[3].split()[0] == "1" and "S07" in lines[3] and "completed" in lines[3] and "1234" in lines[3]

    assert main(["--db", str(db), "list", "--subject", "S07", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [r["id"] for r in rows] == [1] and rows[0]["summary"]["n_samples"] == 1234

    assert main(["--db", str(db), "list", "--status", "faulted"]) == 0
    assert "No sessions match" in capsys.readouterr().out


def test_show_and_missing_ids(db: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--db", str(db), "show", "1"]) == 0
    out = capsys.readouterr().out
    assert "completed (trajectory done)" in out and "rmse_rad" in out and "start" in out

    assert main(["--db", str(db), "show", "99"]) == 2
    captured = capsys.readouterr()
    assert captured.err.strip() == f"orthosis sessions: error: no session 99 in {db}"
    assert "Traceback" not in captured.err

    assert main(["--db", str(db), "list", "--subject", "NOPE"]) == 2
    assert "no subject 'NOPE'" in capsys.readouterr().err


def test_export_writes_csv(db: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "s1.csv"
    assert main(["--db", str(db), "export", "1", "--csv", str(out)]) == 0
    assert "wrote 1234 samples" in capsys.readouterr().out
    lines = out.read_text().splitlines()
    assert lines[0].startswith("tick,t_s,q_des_rad") and len(lines) == 1235

    missing = tmp_path / "none.csv"
    assert main(["--db", str(db), "export", "42", "--csv", str(missing)]) == 2
    assert not missing.exists()
    assert "no session 42" in capsys.readouterr().err


def test_missing_database(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    nowhere = tmp_path / "none.sqlite3"
    assert main(["--db", str(nowhere), "list"]) == 0
    assert "No sessions yet" in capsys.readouterr().out
    assert main(["--db", str(nowhere), "show", "1"]) == 2
    assert "no database" in capsys.readouterr().err
    assert not nowhere.exists()


def test_env_default_database(db: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    parser = argparse.ArgumentParser(prog="orthosis")
    sessions_command.add_parser(parser.add_subparsers(dest="command", required=True))
    monkeypatch.setenv("ORTHOSIS_DB", str(db))
    args = parser.parse_args(["sessions", "show", "1", "--json"])
    assert args.func(args) == 0
    assert json.loads(capsys.readouterr().out)["events"][0]["kind"] == "start"


def test_default_db_path() -> None:
    assert default_db_path({"ORTHOSIS_DB": "/data/o.sqlite3"}) == Path("/data/o.sqlite3")
    assert default_db_path({"XDG_DATA_HOME": "/xdg"}) == Path("/xdg/orthosis/orthosis.sqlite3")
    assert default_db_path({}) == Path.home() / ".local/share/orthosis/orthosis.sqlite3"
