"""The ``orthosis`` CLI: ``reproduce`` writes its files, ``simulate`` its CSV, bad values exit 2."""

from __future__ import annotations

import argparse
import contextlib
import csv
import io
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from control_core.controllers import CONTROLLER_KINDS
from control_core.simulate import SERIES_COLUMNS
from orthosis import cli

CSV_HEAD = list(SERIES_COLUMNS)
TRACKING_S = 2.0


@pytest.fixture(scope="module")
def reproduced(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any], str]:
    out = tmp_path_factory.mktemp("reproduce")
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = cli.main(["reproduce", "--out", str(out), "--tracking-duration", str(TRACKING_S), "--quiet"])
    assert code == 0
    return out, json.loads((out / "results.json").read_text()), buf.getvalue()


def _read_csv(path: Path) -> tuple[list[str], np.ndarray]:
    with path.open() as f:
        header = next(csv.reader(f))
    return header, np.loadtxt(path, delimiter=",", skiprows=1)


def test_results_json_has_the_required_keys(reproduced: tuple[Path, dict[str, Any], str]) -> None:
    _, results, _ = reproduced
    for s in ("A", "B"):
        assert set(results["subjects"][s]["plant"]) == {"J", "tau_g", "A", "B", "K", "q_r"}
        assert all(isinstance(v, float) for v in results["subjects"][s]["plant"].values())
        for c in CONTROLLER_KINDS:
            for key in ("tracking", "tracking_paper_preset"):
                run = results[key][s][c]
                assert run["rmse_rad"] > 0 and 0 < run["max_abs_torque_nm"] <= 18.0
    for c in CONTROLLER_KINDS:
        assert results["safety"][c]["overshoot_rad"] >= 0.0
        assert 0 < results["safety"][c]["max_abs_torque_nm"] <= 18.0
        assert "overshoot_rad" in results["safety_paper_preset"][c]
    assert 0 < results["disturbance"]["max_abs_error_rad"] < 0.2
    assert results["invariants"]["torque_within_limit"] and results["invariants"]["gains_within_limits"]
    assert results["meta"]["config"]["tracking_duration_s"] == TRACKING_S


def test_claims_are_evaluated_for_both_presets(reproduced: tuple[Path, dict[str, Any], str]) -> None:
    out, results, _ = reproduced
    claims = results["claims"]
    ids = {c["id"] for c in claims}
    assert {"apsmc_beats_psmc", "safety_proxy_smooth", "safety_pid_overshoots", "gains_adapt_visibly"} <= ids
    for c in claims:
        assert set(c["verdicts"]) == {"default", "paper"}
        assert all(isinstance(v["held"], bool) and v["detail"] for v in c["verdicts"].values())
    by_id = {c["id"]: c for c in claims}
    assert by_id["safety_proxy_smooth"]["verdicts"]["default"]["held"]
    report = (out / "report.md").read_text()
    assert "apsmc_beats_psmc" in report and "does not hold" in report and "fig8_safety.png" in report


def test_one_csv_per_run_with_the_agreed_header(reproduced: tuple[Path, dict[str, Any], str]) -> None:
    out, results, _ = reproduced
    expected = [f"tracking_{s}_{c}.csv" for s in "AB" for c in CONTROLLER_KINDS]
    expected += [f"safety_A_{c}.csv" for c in CONTROLLER_KINDS] + ["disturbance_A_apsmc.csv"]
    expected += [f"tracking-paper_{s}_{c}.csv" for s in "AB" for c in CONTROLLER_KINDS]
    for name in expected:
        assert (out / name).is_file(), name
    assert set(expected) <= set(results["files"]["csv"])
    header, data = _read_csv(out / "tracking_A_apsmc.csv")
    assert header == CSV_HEAD
    assert data.shape == (int(TRACKING_S / 0.001) + 1, len(header))
    err = data[:, header.index("q_des_rad")] - data[:, header.index("q_true_rad")]
    np.testing.assert_allclose(np.sqrt(np.mean(err**2)), results["tracking"]["A"]["apsmc"]["rmse_rad"], rtol=1e-5)
    tau = header.index("tau_nm")
    for name in results["files"]["csv"]:
        _, d = _read_csv(out / name)
        assert np.max(np.abs(d[:, tau])) <= 18.0


def test_figures_and_report_are_written(reproduced: tuple[Path, dict[str, Any], str]) -> None:
    out, results, _ = reproduced
    for name in results["files"]["figures"].values():
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(results["files"]["figures"]) == 5
    assert (out / "report.md").stat().st_size > 1000


def test_reproduce_prints_the_table_next_to_table_ii(reproduced: tuple[Path, dict[str, Any], str]) -> None:
    _, results, stdout = reproduced
    assert "0.1380" in stdout and "0.0375" in stdout  # paper values
    assert f"{results['tracking']['B']['apsmc']['rmse_rad']:.4f}" in stdout
    assert "report:" in stdout


def test_simulate_writes_the_same_csv(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "case.csv"
    argv = ["simulate", "--subject", "B", "--controller", "psmc", "--kp", "400", "--h", "0.3"]
    argv += ["--trajectory", "safety_step", "--duration", "3", "--switch-time", "1.5", "--out", str(out)]
    assert cli.main(argv) == 0
    printed = capsys.readouterr().out
    assert "RMSE" in printed and "max |torque|" in printed
    header, data = _read_csv(out)
    assert header == CSV_HEAD and data.shape[0] == 3001
    assert np.all(data[:, header.index("kp")] == 400.0)
    assert data[-1, header.index("q_des_rad")] == pytest.approx(-0.2)


def test_simulate_fade_in_and_min_jerk(tmp_path: Path) -> None:
    out = tmp_path / "mj.csv"
    argv = ["simulate", "--trajectory", "min_jerk", "--start", "-1.4", "--end", "-0.5", "--move-time", "1"]
    argv += ["--duration", "2", "--fade-in", "0.5", "--initial-angle", "-1.57", "--out", str(out)]
    assert cli.main(argv) == 0
    header, data = _read_csv(out)
    assert data[0, header.index("q_des_rad")] == pytest.approx(-1.57)
    assert data[0, header.index("q_true_rad")] == pytest.approx(-1.57)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["simulate", "--kp", "-5"], "error: --kp: must be zero or positive"),
        (["simulate", "--kp", "abc"], "error: --kp: invalid float value: 'abc'"),
        (["simulate", "--subject", "Z"], "error: --subject: unknown preset 'Z'"),
        (["simulate", "--subject-db", "/nonexistent.sqlite3", "--subject", "P1"], "error: --subject-db: no database"),
        (["reproduce", "--out", "x", "--subject", "P1"], "error: --subject: --subject and --subject-db go together"),
        (["simulate", "--centre", "-0.3"], "error: --amplitude: leaves the range of motion"),
        (["simulate", "--trajectory", "hold", "--amplitude", "0.3"], "error: --amplitude: does not apply"),
        (
            ["simulate", "--subject-param", "inertia_override_kgm2=-1"],
            "error: --subject-param inertia_override_kgm2: must be within",
        ),
        (["simulate", "--subject-param", "height"], "error: --subject-param: expected NAME=VALUE"),
        (["simulate", "--controller", "apid", "--kp", "5000"], "error: --kp: initial value 5000.0 is outside"),
        (["simulate", "--dt", "0"], "error: --dt: must be positive"),
        (["reproduce", "--out", "x", "--tracking-duration", "-1"], "error: tracking_duration_s: must be positive"),
        (["reproduce"], "error: orthosis reproduce: the following arguments are required: --out"),
    ],
)
def test_bad_values_exit_2_with_a_clear_message(
    argv: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith(message), err
    assert "Traceback" not in err


def test_console_script_exits_2_without_traceback() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "orthosis", "simulate", "--h", "-1"], capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 2
    assert proc.stderr.startswith("error: --h: must be positive")
    assert "Traceback" not in proc.stderr


def test_parser_has_the_core_subcommands() -> None:
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    assert set(sub.choices) == {"serve", "demo", "sessions", "hardware", "reproduce", "simulate", "sweep", "identify"}


def test_python_m_orthosis_lists_every_command() -> None:
    proc = subprocess.run([sys.executable, "-m", "orthosis", "--help"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0
    for command in ("serve", "demo", "sessions", "hardware", "reproduce", "simulate", "sweep", "identify"):
        assert command in proc.stdout
    assert cli.main(["--help"]) == 0


def test_simulate_and_the_reproduction_take_a_stored_subjects_model(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from orthosis.reproduce import ReproductionConfig
    from sessions.store import SessionStore

    db = tmp_path / "clinic.sqlite3"
    with SessionStore(db) as store:
        subject = store.create_subject("P1", body_mass_kg=58, height_m=1.72)
        store.update_subject(subject.id, plant_overrides={"stiffness_nm_rad": 9.0, "viscous_nm_s_rad": 2.5})
    runs = {}
    for name, extra in (("stored", ["--subject-db", str(db), "--subject", "p1"]), ("preset", [])):
        out = tmp_path / f"{name}.csv"
        argv = ["simulate", *extra, "--controller", "pid", "--duration", "1", "--out", str(out)]
        assert cli.main(argv) == 0
        runs[name] = _read_csv(out)
    printed = capsys.readouterr().out
    assert "subject P1 from" in printed and "model entered by hand on" in printed
    header, stored = runs["stored"]
    tau = header.index("tau_nm")
    assert not np.allclose(stored[:, tau], runs["preset"][1][:, tau])
    assert cli.main(["simulate", "--subject-db", str(db), "--subject", "nobody"]) == 2
    assert "no subject 'nobody'" in capsys.readouterr().err
    from orthosis.stored_subject import load_stored_subject

    loaded, provenance = load_stored_subject(db, "P1")
    config = ReproductionConfig(subjects=(("A", loaded),))
    assert config.subject("A").stiffness_nm_rad == 9.0 and config.subject("B").code == "B"
    assert provenance.startswith("entered by hand")
