"""Sample layout, plot decimation, windows and CSV export."""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

import numpy as np
import pytest

from control_core.contract import SAMPLE_FIELDS, SampleFlag
from sessions import SessionStore
from sessions.reader import RAW_DECIMATION_MAX_SAMPLES
from sessions.status import SessionStatus
from sessions.storage.layout import (
    ANALOG_FIELDS,
    T_NOMINAL,
    T_RAW,
    T_RESIDUAL,
    pack_run,
    samples_to_block,
    unpack_chunk,
)
from sessions.storage.overview import OVERVIEW_FIELDS
from testbed.synthetic import sample_block

PERIOD_S = 0.001


def session_with(store: SessionStore, samples: list[tuple[object, ...]]) -> int:
    session_id = store.create_session(None, {}, period_s=PERIOD_S)
    store.append_samples(session_id, samples)  # type: ignore[arg-type]
    store.finish_session(session_id, SessionStatus.COMPLETED)
    return session_id


# -- layout -------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("times", "mode"),
    [
        (lambda tick: tick * PERIOD_S, T_NOMINAL),
        (lambda tick: tick * PERIOD_S + 1e-6 * np.sin(tick), T_RESIDUAL),
        (lambda tick: np.sqrt(tick + 0.5), T_RAW),
    ],
)
def test_chunk_round_trip_is_exact_where_promised(times: object, mode: int) -> None:
    block = samples_to_block(sample_block(500, 1000))
    block[:, 1] = times(block[:, 0])  # type: ignore[operator]
    block[10, 10] = math.nan  # tau_h unknown
    block[11, 11] = int(SampleFlag.KP_LIMIT | SampleFlag.LATE_TICK)
    data, _, _ = pack_run(block, PERIOD_S)
    assert data[0] == mode
    cols = unpack_chunk(data, 500, 1000, PERIOD_S)
    np.testing.assert_array_equal(cols.tick, np.arange(500, 1500))
    np.testing.assert_array_equal(cols.t_s, block[:, 1])  # bit-exact
    np.testing.assert_array_equal(cols.flags, block[:, 11].astype(np.uint32))
    for i, name in enumerate(ANALOG_FIELDS):
        np.testing.assert_array_equal(cols.analog[i], block[:, SAMPLE_FIELDS.index(name)].astype(np.float32))
    assert np.isnan(cols.analog[ANALOG_FIELDS.index("tau_h_nm"), 10])
    # float32 keeps the angles to well under a microradian.
    np.testing.assert_allclose(cols.analog[1], block[:, 3], atol=1e-6, rtol=0)


def test_ticks_with_a_gap_become_separate_chunks(store: SessionStore) -> None:
    samples = sample_block(0, 1500) + sample_block(1600, 400)
    session_id = session_with(store, samples)
    assert store.queries.find_gaps(session_id) == [(1500, 100)]
    assert [h.n for h in store.queries.chunk_headers(session_id)] == [1000, 500, 400]
    assert store.queries.get_session(session_id).summary.n_samples == 1900


# -- decimation ---------------------------------------------------------------------


def check_buckets(plot: dict[str, np.ndarray], full: dict[str, np.ndarray]) -> None:
    """Each pair of points holds the exact min and max of its tick range, in time order."""
    index = {int(t): i for i, t in enumerate(full["tick"])}
    error = full["q_des_rad"] - full["q_rad"]
    for p in range(0, len(plot["tick"]), 2):
        lo, hi = index[int(plot["tick"][p])], index[int(plot["tick"][p + 1])]
        assert plot["t_s"][p] == full["t_s"][lo] and plot["t_s"][p + 1] == full["t_s"][hi]
        for name in OVERVIEW_FIELDS:
            seg = (error if name == "error_rad" else full[name])[lo : hi + 1].astype(np.float32)
            pair = plot[name][p : p + 2]
            if np.all(np.isnan(seg)):
                assert np.all(np.isnan(pair)), name
                continue
            assert sorted(pair) == [np.nanmin(seg), np.nanmax(seg)], name
            if np.argmin(seg) < np.argmax(seg):
                assert pair[0] <= pair[1], name
            elif np.argmin(seg) > np.argmax(seg):
                assert pair[0] >= pair[1], name
        assert plot["flags"][p] == np.bitwise_or.reduce(full["flags"][lo : hi + 1])


@pytest.mark.parametrize("n", [10_000, 60_000], ids=["from-samples", "from-overview"])
def test_decimation_keeps_a_single_spike(store: SessionStore, n: int) -> None:
    assert (n > RAW_DECIMATION_MAX_SAMPLES) == (n == 60_000)
    samples = sample_block(0, n)
    spike_tick = 7 * n // 10 + 37
    spike = list(samples[spike_tick])
    spike[3] = 1.234  # q_rad jumps up for one tick
    spike[5] = -55.5  # tau_nm jumps down
    spike[11] = int(SampleFlag.SAFE_STOP)
    samples[spike_tick] = tuple(spike)
    session_id = session_with(store, samples)

    plot = store.queries.get_samples_decimated(session_id, points=200)
    assert plot.decimated and plot.source_samples == n and 100 <= len(plot) <= 200
    assert plot["q_rad"].max() == np.float32(1.234)
    assert plot["tau_nm"].min() == np.float32(-55.5)
    assert plot["error_rad"].min() == np.float32(np.float32(spike[2]) - np.float32(1.234))
    where = int(np.argmax(plot["q_rad"]))
    bucket = slice(where - where % 2, where - where % 2 + 2)
    assert plot["tick"][bucket][0] <= spike_tick <= plot["tick"][bucket][1]
    assert plot["flags"][where] & SampleFlag.SAFE_STOP
    assert np.count_nonzero(plot["flags"] & SampleFlag.SAFE_STOP) == 2  # only its bucket
    full = store.queries.get_samples_window(session_id, 0.0, n * PERIOD_S)
    check_buckets(plot.columns, full.columns)


def test_decimation_with_gaps_and_nan(store: SessionStore) -> None:
    samples = sample_block(0, 20_000) + sample_block(25_000, 15_000)
    samples = [(*s[:10], math.nan, *s[11:]) for s in samples]  # wearer torque unknown
    session_id = session_with(store, samples)
    plot = store.queries.get_samples_decimated(session_id, points=500)
    assert len(plot) <= 500
    assert not np.any((plot["tick"] >= 20_000) & (plot["tick"] < 25_000))
    assert np.all(np.isnan(plot["tau_h_nm"]))
    assert plot.to_lists()["tau_h_nm"][0] is None
    check_buckets(plot.columns, store.queries.get_samples_window(session_id, 0.0, 100.0).columns)


def test_short_sessions_come_back_whole(store: SessionStore) -> None:
    session_id = session_with(store, sample_block(0, 150))
    plot = store.queries.get_samples_decimated(session_id, points=200)
    assert not plot.decimated and len(plot) == 150
    np.testing.assert_array_equal(plot["tick"], np.arange(150))
    np.testing.assert_array_equal(plot["error_rad"], plot["q_des_rad"] - plot["q_rad"])
    empty = store.create_session(None, {})
    assert len(store.queries.get_samples_decimated(empty)) == 0


# -- windows and export -------------------------------------------------------------


def test_window_is_full_resolution_and_inclusive(store: SessionStore) -> None:
    samples = sample_block(0, 12_000)
    session_id = session_with(store, samples)
    window = store.queries.get_samples_window(session_id, 2.5, 3.5)
    np.testing.assert_array_equal(window["tick"], np.arange(2500, 3501))
    block = samples_to_block(samples)[2500:3501]
    np.testing.assert_array_equal(window["t_s"], block[:, 1])
    np.testing.assert_array_equal(window["q_des_rad"], block[:, 2].astype(np.float32))
    np.testing.assert_array_equal(window["flags"], block[:, 11].astype(np.int64))
    assert len(store.queries.get_samples_window(session_id, 20.0, 30.0)) == 0


def test_export_matches_the_samples(store: SessionStore, tmp_path: Path) -> None:
    samples = sample_block(0, 4_321) + sample_block(5_000, 1_000)
    samples[7] = (*samples[7][:10], math.nan, *samples[7][11:])
    session_id = session_with(store, samples)
    out = tmp_path / "export" / "s.csv"
    out.parent.mkdir()
    assert store.queries.export_csv(session_id, out) == len(samples)
    buffer = io.StringIO()
    store.queries.export_csv(session_id, buffer)
    assert out.read_text() == buffer.getvalue()

    rows = list(csv.reader(io.StringIO(buffer.getvalue())))
    assert tuple(rows[0]) == SAMPLE_FIELDS
    assert len(rows) == len(samples) + 1
    for original, row in zip(samples, rows[1:], strict=True):
        assert int(row[0]) == original[0] and float(row[1]) == original[1]  # exact
        assert int(row[11]) == original[11]
        for i in range(2, 11):
            value = np.float32(float(row[i]))
            expected = np.float32(original[i])
            assert value == expected or (math.isnan(value) and math.isnan(expected)), (row, original)


def test_export_pages_through_many_chunks(store: SessionStore) -> None:
    session_id = store.create_session(None, {})
    store.append_samples(session_id, sample_block(0, 15_000), chunk_ticks=100)  # 150 chunks, 3 pages
    assert len(store.queries.chunk_headers(session_id)) == 150
    buffer = io.StringIO()
    assert store.queries.export_csv(session_id, buffer) == 15_000
    ticks = [int(line.split(",", 1)[0]) for line in buffer.getvalue().splitlines()[1:]]
    assert ticks == list(range(15_000))
