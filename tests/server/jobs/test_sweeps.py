"""Population sweeps through the REST API, on the real app: checks, a run, downloads, cancel.

One server for the module (simulated leg). Sweeps run in the worker process the server
starts (``python -m sweeps.worker``), so these tests also show that a sweep is
never computed in the server's process and that a session starts while one runs.
"""

from __future__ import annotations

import io
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import httpx
import pytest

from testbed.servers import free_port
from tests.support import REPO_ROOT
from tests.support.runtime import STALL_TOLERANT_SAFETY
from tests.support.servers import clean_env, serve_command, stop, wait_healthy

pq = pytest.importorskip("pyarrow.parquet")

SHORT = {"tracking_duration_s": 1.0, "safety_duration_s": 3.0, "disturbance_duration_s": 3.5}
LONG = {"cases": 400, "chunk_size": 10, "seed": 2}
"""A sweep that runs for a while (40 chunks), to be cancelled."""


@pytest.fixture(scope="module")
def subject_id(client: httpx.Client) -> int:
    r = client.post("/api/subjects", json={"code": "P01", "body_mass_kg": 64, "height_m": 1.70})
    assert r.status_code == 201, r.text
    return int(r.json()["id"])


def _wait(client: httpx.Client, sweep_id: int, states: tuple[str, ...], timeout_s: float = 180.0) -> dict[str, Any]:
    deadline = time.monotonic() + timeout_s
    while True:
        status: dict[str, Any] = client.get(f"/api/sweeps/{sweep_id}").json()
        if status["state"] in states:
            return status
        assert time.monotonic() < deadline, f"sweep {sweep_id} still {status['state']}"
        time.sleep(0.2)


@pytest.mark.parametrize(
    ("body", "loc", "words"),
    [
        ({"parameters": {"plant.J": {"dist": "uniform", "min": -0.1, "max": 0.5}}}, ["parameters", "plant.J"],
         "outside the parameter's domain"),
        ({"parameters": {"plant.J": {"dist": "uniform", "min": 0.5, "max": 0.3}}}, ["parameters", "plant.J"],
         "must be below max"),
        ({"parameters": {"plant.J": {"dist": "normal", "mean": 0.05, "sigma": 0.2}}}, ["parameters", "plant.J"],
         "of its mass outside"),
        ({"parameters": {"plant.inertia": 0.4}}, ["parameters", "plant.inertia"], "unknown parameter"),
        ({"sweep": {"cases": 20000, "chunk_size": 20000, "tracking_duration_s": 600}}, ["sweep", "chunk_size"],
         "GiB available"),
        ({"sweep": {"laws": ["lqr"]}}, ["sweep", "laws"], "non-empty list"),
        ({"subjects": {"X": {"subject_id": 999}}}, ["subjects", "X", "subject_id"], "no subject 999"),
    ],
)  # fmt: skip
def test_bad_sweeps_are_refused_naming_the_field(
    client: httpx.Client, body: dict[str, Any], loc: list[str], words: str
) -> None:
    before = client.get("/api/sweeps").json()
    r = client.post("/api/sweeps", json={"subjects": {"A": {"around": "A"}}, **body})
    assert r.status_code == 422, r.text
    item = r.json()["detail"][0]
    assert item["loc"] == ["body", *loc]
    assert words in item["msg"]
    assert client.get("/api/sweeps").json() == before  # nothing was started or written


def test_a_sweep_around_a_stored_patient_runs_in_a_worker_and_returns_its_results(
    client: httpx.Client, subject_id: int
) -> None:
    body = {"sweep": {"cases": 6, "chunk_size": 3, "seed": 5, **SHORT},
            "subjects": {"P01": {"subject_id": subject_id, "spread": 0.2}}}  # fmt: skip
    r = client.post("/api/sweeps", json=body)
    assert r.status_code == 202, r.text
    started = r.json()
    assert started["request"]["populations"] == ["P01"] and started["total"] == 2
    done = _wait(client, started["id"], ("done", "failed"))
    assert done["state"] == "done", done
    assert done["pid"] == started["worker_pid"] != os.getpid()  # computed by the worker, not in the server
    assert done["done"] == done["total"] == 2 and done["rows"] == 6 * 4
    res = client.get(f"/api/sweeps/{started['id']}/results").json()
    assert set(res["summary"]["p_beats"]["P01"]) == {"apsmc_beats_psmc", "apid_beats_pid"}
    rmse = res["values"]["metrics"]["tracking.rmse_rad"]["values"]["P01"]
    assert set(rmse) == {"pid", "apid", "psmc", "apsmc"} and all(len(v) == 6 for v in rmse.values())
    assert {"report.md", "cases.parquet", "sweep.toml", "rmse_by_law.png"} <= set(res["files"])
    files = f"/api/sweeps/{started['id']}/files"
    assert "Robustness sweep" in client.get(f"{files}/report.md").text
    table = pq.read_table(io.BytesIO(client.get(f"{files}/cases.parquet").content))
    assert table.num_rows == 24 and sorted(set(table.column("subject").to_pylist())) == ["P01"]
    assert client.get(f"{files}/rmse_by_law.png").content[:4] == b"\x89PNG"
    assert client.get(f"{files}/status.json").status_code == 404
    assert client.get(f"{files}/..%2Forthosis.sqlite3").status_code == 404


def test_one_sweep_at_a_time_a_session_meanwhile_and_cancel(client: httpx.Client, subject_id: int) -> None:
    r = client.post("/api/sweeps", json={"sweep": LONG, "subjects": {"A": {"around": "A", "spread": 0.2}}})
    assert r.status_code == 202, r.text
    sweep_id = r.json()["id"]
    running = _wait(client, sweep_id, ("running",), timeout_s=60.0)
    pid = running["pid"]
    if sys.platform.startswith("linux"):
        assert os.sched_getscheduler(pid) == os.SCHED_IDLE
        assert int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[16]) == 19  # nice
    second = client.post("/api/sweeps", json={"subjects": {"A": {"around": "A"}}})
    assert second.status_code == 409 and "one sweep runs at a time" in second.json()["detail"]
    session = {"subject_id": subject_id, "trajectory": {"kind": "hold", "angle_rad": -1.2, "duration_s": 0.5},
               "safety": STALL_TOLERANT_SAFETY}  # fmt: skip
    assert client.post("/api/sessions", json=session).status_code == 201
    assert client.post(f"/api/sweeps/{sweep_id}/cancel").status_code == 202
    ended = _wait(client, sweep_id, ("cancelled", "failed"), timeout_s=60.0)
    assert ended["state"] == "cancelled", ended
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)
    assert client.get(f"/api/sweeps/{sweep_id}/results").status_code == 409
    assert client.post(f"/api/sweeps/{sweep_id}/cancel").status_code == 409
    assert client.delete(f"/api/sweeps/{sweep_id}").status_code == 204
    assert client.get(f"/api/sweeps/{sweep_id}").status_code == 404


_WITHOUT_EXTRA = """
import sys
from importlib.abc import MetaPathFinder

class Missing(MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in ("pyarrow", "numba"):
            raise ModuleNotFoundError(f"No module named {name!r}")
        return None

sys.meta_path.insert(0, Missing())
from orthosis.cli import main
sys.exit(main(sys.argv[1:]))
"""


def test_without_the_sweep_extra_the_server_says_which_extra(tmp_path: Path) -> None:
    port = free_port()
    command = [sys.executable, "-c", _WITHOUT_EXTRA, *serve_command(tmp_path / "db.sqlite3", port)[3:]]
    proc = subprocess.Popen(command, cwd=REPO_ROOT, env=clean_env(), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)  # fmt: skip
    try:
        url = f"http://127.0.0.1:{port}"
        wait_healthy(proc, url)
        r = httpx.post(url + "/api/sweeps", json={"subjects": {"A": {"around": "A"}}}, timeout=10)
        assert r.status_code == 503
        assert "numba, pyarrow" in r.json()["detail"] and "'sweep' extra" in r.json()["detail"]
        assert httpx.get(url + "/api/sweeps/options", timeout=10).status_code == 503
        assert httpx.get(url + "/api/sweeps", timeout=10).json() == []
        assert httpx.get(url + "/api/status", timeout=10).status_code == 200
    finally:
        stop(proc)
