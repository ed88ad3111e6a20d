"""Running sweeps for real: Parquet chunks, interruption and resume, the report's numbers."""

from __future__ import annotations

import signal
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from control_core.controllers import controller_preset
from control_core.plant import PlantParams
from control_core.simulate import simulate
from control_core.trajectories import Sine
from orthosis.cli import main
from sweeps import parse_config, run_sweep
from sweeps.parameters import PLANT_FIELDS
from tests.support.sweep import SMALL, assert_same_rows


def test_a_sweep_writes_one_row_per_case_population_and_law(tmp_path: Path) -> None:
    cfg = parse_config(SMALL)
    res = run_sweep(cfg, tmp_path / "out")
    files = sorted((tmp_path / "out" / "cases").glob("*.parquet"))
    assert [f.name for f in files] == ["chunk-00000.parquet", "chunk-00001.parquet", "chunk-00002.parquet"]
    table = pq.read_table(tmp_path / "out" / "cases")
    assert table.num_rows == 6 * 2 * 4
    for name in (
        "case",
        "subject",
        "law",
        "plant.J",
        "nonideal.backlash_rad",
        "tracking.rmse_rad",
        "safety.overshoot_rad",
        "disturbance.max_abs_deviation_in_window_rad",
        "tracking.tripped",
    ):
        assert name in table.column_names
    assert sorted(set(table.column("law").to_pylist())) == ["apid", "apsmc", "pid", "psmc"]
    # The two populations share each case's device draw and relative patient draw.
    rows = table.to_pylist()
    a = {(r["case"], r["law"]): r for r in rows if r["subject"] == "A"}
    b = {(r["case"], r["law"]): r for r in rows if r["subject"] == "B"}
    assert all(a[k]["nonideal.backlash_rad"] == b[k]["nonideal.backlash_rad"] for k in a)
    assert len({r["plant.J"] for r in rows if r["subject"] == "A"}) == 6
    # Report numbers come from the dataset.
    beats = [a[(c, "apsmc")]["tracking.rmse_rad"] < a[(c, "psmc")]["tracking.rmse_rad"] for c in range(6)]
    untripped = not any(a[(c, k)]["tracking.tripped"] for c in range(6) for k in ("apsmc", "psmc"))
    if untripped:
        assert res.summary["p_beats"]["A"]["apsmc_beats_psmc"] == pytest.approx(np.mean(beats))
    report = (tmp_path / "out" / "report.md").read_text(encoding="utf-8")
    for heading in (
        "## Tracking RMSE per law",
        "P(APSMC beats PSMC)",
        "## Safety test",
        "## Safe stops",
        "## The paper's claims, case by case",
        "Table II's ranking and magnitudes",
    ):
        assert heading in report
    assert all((tmp_path / "out" / name).is_file() for name in res.figures)
    assert "rmse_by_law.png" in res.figures


def test_an_ideal_sweep_row_equals_the_scalar_simulator(tmp_path: Path) -> None:
    text = """
[sweep]
cases = 2
seed = 5
tests = ["tracking"]
laws = ["apsmc"]
supervisor = false
tracking_duration_s = 1.0
[subjects.A]
around = "A"
spread = 0.2
"""
    row = run_sweep(parse_config(text), tmp_path / "out").table.to_pylist()[1]
    plant = PlantParams(**{field: row[f"plant.{symbol}"] for symbol, field in PLANT_FIELDS.items()})
    traj = Sine(row["trajectory.centre_rad"], row["trajectory.amplitude_rad"], duration_s=1.0)  # the paper's sine
    ref = simulate(plant, controller_preset("apsmc"), traj, initial_velocity_rad_s=traj.velocity(0.0))
    assert row["tracking.rmse_rad"] == pytest.approx(ref.rmse_rad(), abs=1e-12)
    assert row["tracking.final_kp"] == pytest.approx(float(ref["kp"][-1]), rel=1e-9)


class _StopAfter:
    """A progress callback that interrupts the sweep after ``n`` chunks."""

    def __init__(self, n: int) -> None:
        self.n = n

    def __call__(self, done: int, total: int, label: str) -> None:
        if label.startswith("chunk") and done >= self.n:
            raise KeyboardInterrupt


def test_interrupted_sweep_keeps_its_chunks_and_resumes_to_the_same_rows(tmp_path: Path) -> None:
    cfg = parse_config(SMALL)
    full = run_sweep(cfg, tmp_path / "full").table
    with pytest.raises(KeyboardInterrupt):
        run_sweep(cfg, tmp_path / "cut", progress=_StopAfter(1))
    assert len(list((tmp_path / "cut" / "cases").glob("*.parquet"))) == 1
    assert not (tmp_path / "cut" / "report.md").exists()
    first = (tmp_path / "cut" / "cases" / "chunk-00000.parquet").stat().st_mtime_ns
    resumed = run_sweep(cfg, tmp_path / "cut", resume=True)
    assert resumed.chunks_run == 2
    assert (tmp_path / "cut" / "cases" / "chunk-00000.parquet").stat().st_mtime_ns == first
    assert_same_rows(resumed.table, full)


def test_same_seed_same_rows_other_seed_other_rows(tmp_path: Path) -> None:
    cfg = parse_config(SMALL)
    again = run_sweep(cfg, tmp_path / "again").table
    assert_same_rows(again, run_sweep(cfg, tmp_path / "again2").table)
    other = run_sweep(parse_config(SMALL.replace("seed = 11", "seed = 12")), tmp_path / "other").table
    assert not np.array_equal(other.column("plant.J").to_numpy(), again.column("plant.J").to_numpy())


def test_cli_refuses_to_mix_sweeps_and_resumes(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cfg = tmp_path / "sweep.toml"
    cfg.write_text(SMALL, encoding="utf-8")
    out = tmp_path / "out"
    assert main(["sweep", "--config", str(cfg), "--out", str(out), "--quiet"]) == 0
    assert "report:" in capsys.readouterr().out
    assert main(["sweep", "--config", str(cfg), "--out", str(out), "--quiet"]) == 2
    assert "add --resume" in capsys.readouterr().err
    assert main(["sweep", "--config", str(cfg), "--out", str(out), "--quiet", "--resume"]) == 0
    other = tmp_path / "other.toml"
    other.write_text(SMALL.replace("seed = 11", "seed = 3"), encoding="utf-8")
    assert main(["sweep", "--config", str(other), "--out", str(out), "--quiet", "--resume"]) == 2
    assert "another configuration" in capsys.readouterr().err


@pytest.fixture
def sigint_as(request: pytest.FixtureRequest) -> Iterator[None]:
    """SIGINT handled as the test's parameter says (Python's own handler by default), for
    the test only: a test run started in the background inherits SIGINT ignored."""
    handler = getattr(request, "param", signal.default_int_handler)
    before = signal.signal(signal.SIGINT, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, before)


def press_ctrl_c_at(monkeypatch: pytest.MonkeyPatch, at_chunk: int, presses: int = 1) -> Callable[..., object]:
    """Raise a real SIGINT ``presses`` times in this process as chunk ``at_chunk`` starts (at
    that chunk, not at a moment of the clock); the real ``run_chunk`` is returned."""
    import sweeps.runner

    real_run_chunk: Callable[..., object] = sweeps.runner.run_chunk

    def pressing(config: object, chunk: int, **kwargs: object) -> object:
        if chunk == at_chunk:
            for _ in range(presses):
                signal.raise_signal(signal.SIGINT)
        return real_run_chunk(config, chunk, **kwargs)

    monkeypatch.setattr(sweeps.runner, "run_chunk", pressing)
    return real_run_chunk


@pytest.mark.usefixtures("sigint_as")
def test_ctrl_c_on_the_command_line_keeps_chunks_and_resume_finishes(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import sweeps.runner

    # A real SIGINT while the second of three chunks is computed. Python's default handler
    # would raise inside the chunk and lose it; the sweep's handler lets the chunk finish
    # and stops after it.
    real_run_chunk = press_ctrl_c_at(monkeypatch, 1)
    cfg = tmp_path / "sweep.toml"
    cfg.write_text(SMALL, encoding="utf-8")
    out = tmp_path / "out"
    argv = ["sweep", "--config", str(cfg), "--out", str(out), "--quiet"]
    assert main(argv) == 130
    err = capsys.readouterr().err
    assert "interrupted: 2 of 3 chunks kept" in err and "--resume" in err
    assert sorted(p.name for p in (out / "cases").glob("*.parquet")) == ["chunk-00000.parquet", "chunk-00001.parquet"]
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler, "the sweep's handler was left in place"
    monkeypatch.setattr(sweeps.runner, "run_chunk", real_run_chunk)
    assert main([*argv, "--resume"]) == 0
    assert_same_rows(pq.read_table(out / "cases"), run_sweep(parse_config(SMALL), tmp_path / "full").table)


@pytest.mark.usefixtures("sigint_as")
def test_a_second_ctrl_c_stops_inside_the_chunk(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    press_ctrl_c_at(monkeypatch, 0, presses=2)
    with pytest.raises(KeyboardInterrupt):
        run_sweep(parse_config(SMALL), tmp_path / "out")
    assert not list((tmp_path / "out" / "cases").glob("*.parquet"))
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


@pytest.mark.parametrize("sigint_as", [signal.SIG_IGN], indirect=True)
@pytest.mark.usefixtures("sigint_as")
def test_a_sweep_started_with_ctrl_c_ignored_keeps_ignoring_it(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # A sweep started in the background (`&` in a script, no job control) inherits SIGINT ignored;
    # a Ctrl+C meant for the terminal's foreground then neither stops nor breaks it.
    press_ctrl_c_at(monkeypatch, 1)
    cfg = tmp_path / "sweep.toml"
    cfg.write_text(SMALL, encoding="utf-8")
    out = tmp_path / "out"
    assert main(["sweep", "--config", str(cfg), "--out", str(out), "--quiet"]) == 0
    assert len(list((out / "cases").glob("*.parquet"))) == 3
    assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
