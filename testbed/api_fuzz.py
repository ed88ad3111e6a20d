"""The API fuzz shared by ``benchmarks/fuzz_api.py`` and ``tests/server/test_fuzz.py``.

:func:`run_fuzz` runs schemathesis' ``st run --checks all`` against a server's OpenAPI
document, with the hooks of :mod:`testbed.fuzz_hooks` (each fuzzed start is e-stopped
at once) and ``testbed/schemathesis.toml`` (why a cross-field 422 counts as accepting
schema-valid data), and counts requests, operations and failed checks from its report.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
HERE = Path(__file__).resolve().parent
TOKEN = "fuzz-token-0123456789"


def run_fuzz(
    url: str, *, max_examples: int, workers: int, seed: int, report_dir: Path, token: str | None = TOKEN
) -> dict[str, Any]:
    """Run ``st run --checks all`` against the server at ``url``; counts from its JSON report.

    ``token``: the server's token, sent with every request (None: a server without one).
    """
    report = report_dir / "report.ndjson"
    env = {
        **os.environ,
        "SCHEMATHESIS_HOOKS": "testbed.fuzz_hooks",
        "ORTHOSIS_FUZZ_URL": url,
        "ORTHOSIS_FUZZ_TOKEN": token or "",
    }
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")])
    st = Path(sys.executable).with_name("st")
    config = HERE / "schemathesis.toml"
    cmd = [str(st), "--config-file", str(config), "run", f"{url}/openapi.json", "--checks", "all"]
    cmd += ["--max-examples", str(max_examples)]
    cmd += ["--workers", str(workers), "--seed", str(seed)]
    if token is not None:
        cmd += ["-H", f"Authorization: Bearer {token}"]
    cmd += ["--report", "ndjson", "--report-ndjson-path", str(report), "--continue-on-failure", "--no-color"]
    cmd += ["--request-timeout", "30", "--suppress-health-check", "all"]
    started = time.monotonic()
    # Run in the report's folder: schemathesis keeps a cache of its own in the working folder.
    done = subprocess.run(cmd, env=env, cwd=report_dir, capture_output=True, text=True, check=False)
    seconds = time.monotonic() - started
    return {
        "exit_code": done.returncode,
        "seconds": round(seconds, 1),
        "output": done.stdout + done.stderr,
        **_count(report),
    }


def _count(report: Path) -> dict[str, Any]:
    """Requests, operations and failed checks in schemathesis' NDJSON event stream."""
    requests = 0
    failures: dict[str, int] = {}
    operations: set[str] = set()
    if not report.exists():
        return {"requests": 0, "operations": 0, "failures": {"no report": 1}}
    for line in report.read_text().splitlines():
        finished = json.loads(line).get("ScenarioFinished")
        if not isinstance(finished, dict):
            continue
        recorder = finished.get("recorder") or {}
        label = recorder.get("label", "")
        if label and not label.startswith("Stateful"):
            operations.add(label)
        requests += len(recorder.get("interactions") or {})
        for checks in (recorder.get("checks") or {}).values():
            for check in checks:
                if check.get("status") == "failure":
                    key = f"{check['name']}: {label}"
                    failures[key] = failures.get(key, 0) + 1
    return {"requests": requests, "operations": len(operations), "failures": failures}
