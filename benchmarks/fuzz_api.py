"""Fuzz the whole API from its OpenAPI document with schemathesis (``--checks all``).

Starts the real app under uvicorn on a loopback port (``server.testing.ServerThread``,
a token, a temporary database with the demo subjects, the loop in a thread of the
server so that fuzzed starts spawn no process; each one is e-stopped at once by
``benchmarks/fuzz_hooks.py``), then runs ``st run --checks all`` against it with
``--max-examples`` per operation (configuration: ``benchmarks/schemathesis.toml``, which
says why a 422 of a cross-field check counts as accepting schema-valid data). The
back-off on wrong tokens is widened for the run (the fuzz sends thousands of wrong
logins from one address; 429 is tested on its own).

Prints schemathesis' summary and, as its last line, one JSON object: requests sent,
operations, failures found (server errors, schema violations, ...), seconds.

Target (issue 11): at least 5,000 requests, no server error, no schema violation.

Usage: ``python benchmarks/fuzz_api.py [--max-examples 300] [--workers 2] [--seed 1]``
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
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
        "SCHEMATHESIS_HOOKS": "fuzz_hooks",
        "ORTHOSIS_FUZZ_URL": url,
        "ORTHOSIS_FUZZ_TOKEN": token or "",
    }
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT / "benchmarks"), str(ROOT), env.get("PYTHONPATH", "")])
    st = Path(sys.executable).with_name("st")
    config = ROOT / "benchmarks" / "schemathesis.toml"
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


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--max-examples", type=int, default=300)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--no-token", action="store_true", help="fuzz a server without a token (loopback mode)")
    args = parser.parse_args()
    token = None if args.no_token else TOKEN
    sys.path.insert(0, str(ROOT))
    from server.ratelimit import FailedAuthLimiter
    from server.settings import Settings
    from server.testing import ServerThread

    with tempfile.TemporaryDirectory() as tmp:
        settings = Settings(db_path=Path(tmp) / "fuzz.sqlite3", token=token, viewer=False, demo_subjects=True)
        with ServerThread(settings.with_updates(loop_in_process=False)) as srv:
            srv.app.state.auth_limiter = FailedAuthLimiter(burst=10**9)
            result = run_fuzz(
                srv.url,
                max_examples=args.max_examples,
                workers=args.workers,
                seed=args.seed,
                report_dir=Path(tmp),
                token=token,
            )
    output = result.pop("output")
    errors_at = output.find("= ERRORS =")
    if errors_at >= 0:  # network errors and the like: shown whole, before the summary
        print(output[errors_at : errors_at + 4000])
    print(output[-6000:])
    summary = {
        "benchmark": "fuzz_api",
        "checks": "all",
        "token": token is not None,
        "seed": args.seed,
        "max_examples": args.max_examples,
        **result,
    }
    summary["met"] = summary["requests"] >= 5000 and not summary["failures"] and summary["exit_code"] == 0
    print(json.dumps(summary))
    return 0 if summary["met"] else 1


if __name__ == "__main__":
    sys.exit(main())
