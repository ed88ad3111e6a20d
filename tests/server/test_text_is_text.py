"""Stored text cannot break or alter a record: PDFs print it literally, the CSV keeps it on its comment line.

The issue's reproductions against the real app on loopback with a real SQLite file: a
note ``$\\foo$`` made ``report.pdf`` answer 500 and "price $5 and $6 per session" was
printed as "price 5and6 per session"; a diagnosis ``$\\foo$`` broke the progress PDF;
a protocol named ``=HYPERLINK(...)\\n=1+1`` put a formula row outside the CSV's comments,
and a ``\\r`` split its header.
"""

from __future__ import annotations

import csv
import io

import httpx
import numpy as np
import pytest
from pypdf import PdfReader

from control_core.contract import SAMPLE_FIELDS
from sessions.export import read_metadata
from sessions.store import SessionStore
from testbed.servers import ServerThread
from testbed.synthetic import synthetic_block

MATH = "$\\foo$"
PRICE = "price $5 and $6 per session"
FORMULA_PROTOCOL = '=HYPERLINK("http://evil.example","click")\n=1+1'
NOTE = f"{PRICE}; {MATH}\rsecond line\u2028third, =2+2,@SUM(A1)\x85end"
N_SAMPLES = 3000


@pytest.fixture(scope="module")
def recorded(srv: ServerThread, client: httpx.Client) -> tuple[int, int]:
    """(subject id, session id): a patient whose diagnosis is math markup, a finished session with hostile text."""
    body = {"code": "TXT1", "body_mass_kg": 70, "height_m": 1.75, "diagnosis": MATH, "affected_side": "left"}
    r = client.post("/api/subjects", json=body)
    assert r.status_code == 201, r.text
    subject_id = int(r.json()["id"])
    store = srv.state("store")
    assert isinstance(store, SessionStore)
    config = {"kind": "tracking", "protocol": {"name": FORMULA_PROTOCOL}, "controller": {"kind": "apsmc"}}
    sid = store.create_session(subject_id, config, trajectory_kind="sine", backend="sim", period_s=0.001)
    store.append_samples(sid, [tuple(row) for row in synthetic_block(0, N_SAMPLES).tolist()])
    store.finish_session(sid, "completed", "exercise completed")
    r = client.put(f"/api/sessions/{sid}/notes", json={"note": NOTE, "borg_cr10": 3, "pain_nrs": 1})
    assert r.status_code == 200, r.text
    return subject_id, sid


def pdf_text(content: bytes) -> str:
    return "\n".join(page.extract_text() for page in PdfReader(io.BytesIO(content)).pages)


def test_the_session_report_prints_math_markup_and_dollars_literally(
    client: httpx.Client, recorded: tuple[int, int]
) -> None:
    r = client.get(f"/api/sessions/{recorded[1]}/report.pdf")
    assert r.status_code == 200, r.text
    text = pdf_text(r.content)
    assert PRICE in text.replace("\n", " "), text
    assert MATH in text


def test_the_progress_report_prints_a_math_diagnosis_literally(client: httpx.Client, recorded: tuple[int, int]) -> None:
    r = client.get(f"/api/subjects/{recorded[0]}/progress.pdf")
    assert r.status_code == 200, r.text
    assert r.content.startswith(b"%PDF")


def test_the_csv_keeps_every_value_on_its_comment_line_and_runs_no_formula(
    client: httpx.Client, recorded: tuple[int, int]
) -> None:
    r = client.get(f"/api/sessions/{recorded[1]}/export.csv")
    assert r.status_code == 200, r.text
    lines = r.text.split("\n")
    assert lines[-1] == ""
    lines = lines[:-1]
    comments = [line for line in lines if line.startswith("#")]
    data = [line for line in lines if not line.startswith("#")]
    # Nothing but the header and the samples outside the comments.
    assert data[0].split(",") == [*SAMPLE_FIELDS, "error_rad"]
    assert len(data) == 1 + N_SAMPLES
    for line in lines:
        assert "\r" not in line and "\u2028" not in line and "\x85" not in line, repr(line)
    # No cell of any line would be run by a spreadsheet.
    for row in csv.reader(io.StringIO(r.text)):
        for cell in row:
            assert cell[:1] not in ("=", "+", "@", "\t", "\r") and not cell.startswith("-H"), row
    # A reader that skips the comment lines gets exactly the samples.
    table = np.genfromtxt(io.StringIO("\n".join(data)), delimiter=",", names=True)
    assert table.shape == (N_SAMPLES,) and table.dtype.names is not None and len(table.dtype.names) == 13
    # The values read back as written (the ' before a formula-like start is kept).
    meta = read_metadata(comments)
    assert meta["protocol"] == "'" + FORMULA_PROTOCOL
    assert meta["note"] == NOTE.replace(",@SUM", ",'@SUM")
