"""The same sweep on a real Dask cluster (two worker processes on loopback), and Sobol indices."""

from __future__ import annotations

from pathlib import Path

import pytest

from orthosis.cli import main
from sweeps import parse_config, run_sweep
from sweeps.store import read_dataset
from tests.support.sweep import SMALL, assert_same_rows


def test_cluster_rows_equal_the_single_process_rows(tmp_path: Path) -> None:
    from distributed import Client, LocalCluster

    cfg = parse_config(SMALL)
    local = run_sweep(cfg, tmp_path / "local").table
    with (
        LocalCluster(  # type: ignore[no-untyped-call]
            n_workers=2, processes=True, host="127.0.0.1", threads_per_worker=1, dashboard_address=None
        ) as cluster,
        Client(cluster) as client,  # type: ignore[no-untyped-call]
    ):
        seen: list[int] = []
        res = run_sweep(cfg, tmp_path / "dask", client=client, progress=lambda d, t, label: seen.append(d))
        assert res.chunks_run == cfg.n_chunks
        assert seen[-1] == cfg.n_chunks
        cfg_file = tmp_path / "sweep.toml"
        cfg_file.write_text(SMALL, encoding="utf-8")
        argv = [
            "sweep",
            "--config",
            str(cfg_file),
            "--out",
            str(tmp_path / "cli"),
            "--cluster",
            cluster.scheduler_address,
        ]
        assert main([*argv, "--quiet"]) == 0
    assert_same_rows(res.table, local)
    assert_same_rows(read_dataset(tmp_path / "cli"), local)


SOBOL = """
[sweep]
cases = 64
seed = 2
sensitivity = true
laws = ["pid", "apsmc"]
tests = ["tracking"]
supervisor = false
tracking_duration_s = 1.0
[subjects.A]
around = "A"
[parameters]
"controller.kp" = { dist = "uniform", min = 150.0, max = 600.0 }
"nonideal.random_burst_width_s" = { dist = "uniform", min = 0.2, max = 0.6 }
"""


def test_sobol_indices_find_the_factor_that_matters(tmp_path: Path) -> None:
    cfg = parse_config(SOBOL)
    assert cfg.base_samples == 16 and cfg.cases == 64
    res = run_sweep(cfg, tmp_path / "out")
    sob = res.summary["sobol"]["metrics"]["tracking RMSE PID (A)"]
    # Without bursts their width cannot matter: its indices vanish exactly.
    assert sob["nonideal.random_burst_width_s"]["ST"] == pytest.approx(0.0, abs=1e-12)
    assert sob["nonideal.random_burst_width_s"]["S1"] == pytest.approx(0.0, abs=1e-12)
    assert sob["controller.kp"]["ST"] > 0.8
    assert "sobol.png" in res.figures
    assert "## Which factor drives each metric (Sobol indices)" in res.report_path.read_text(encoding="utf-8")
