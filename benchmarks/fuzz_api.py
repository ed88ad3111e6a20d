"""Fuzz the whole API from its OpenAPI document with schemathesis (``--checks all``).

Starts the real app under uvicorn on a loopback port (``testbed.servers.ServerThread``,
a token, a temporary database with the demo subjects, the loop in a thread of the
server so that fuzzed starts spawn no process; each one is e-stopped at once by
``testbed/fuzz_hooks.py``), then runs ``st run --checks all`` against it with
``--max-examples`` per operation (configuration: ``testbed/schemathesis.toml``, which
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
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from testbed.api_fuzz import TOKEN, run_fuzz  # noqa: E402


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--max-examples", type=int, default=300)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--no-token", action="store_true", help="fuzz a server without a token (loopback mode)")
    args = parser.parse_args()
    token = None if args.no_token else TOKEN
    from server.http.ratelimit import FailedAuthLimiter
    from server.settings import Settings
    from testbed.servers import ServerThread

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
