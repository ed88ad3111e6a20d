"""The whole API fuzzed from its own OpenAPI document (schemathesis, ``--checks all``).

A bounded run of the fuzz of ``benchmarks/fuzz_api.py`` (:mod:`testbed.api_fuzz`) (the benchmark runs at least 5,000
requests) against the real app under uvicorn on a loopback port: no server error, no
answer outside the documented statuses and schemas, every operation reached.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from server.http.ratelimit import FailedAuthLimiter
from testbed.api_fuzz import TOKEN, run_fuzz
from testbed.servers import ServerThread


@pytest.fixture(scope="module")
def server_settings() -> dict[str, Any]:
    return {"token": TOKEN, "viewer": False, "demo_subjects": True, "loop_in_process": False}


@pytest.mark.timeout(600)  # beside two CPU-bound programs and the rest of the suite it took over 240 s
def test_the_fuzz_finds_no_server_error_and_no_schema_violation(srv: ServerThread, tmp_path: Path) -> None:
    # The fuzz sends thousands of wrong logins from 127.0.0.1; the back-off has its own tests.
    srv.app.state.auth_limiter = FailedAuthLimiter(burst=10**9)
    result = run_fuzz(srv.url, max_examples=10, workers=1, seed=11, report_dir=tmp_path)
    assert result["failures"] == {}, result["output"][-4000:]
    assert result["exit_code"] == 0, result["output"][-4000:]
    methods = {"get", "post", "put", "patch", "delete"}
    operations = sum(len(methods & set(item)) for item in srv.app.openapi()["paths"].values())
    assert result["operations"] == operations
    assert result["requests"] >= 1000
