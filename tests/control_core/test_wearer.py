"""The EMG-driven wearer torque model."""

from __future__ import annotations

import math

import numpy as np
import pytest

from control_core.validation import ParameterError
from control_core.wearer import (
    PAPER_DISTURBANCE,
    RELAXED,
    WEARER_PRESETS,
    EmgBurst,
    WearerParams,
    WearerState,
    wearer_step,
)

DT = 0.001


def _run(params: WearerParams, duration_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    state = WearerState(0.0)
    emg, act, tau = [], [], []
    for k in range(round(duration_s / DT)):
        state, out = wearer_step(params, state, k * DT, DT)
        emg.append(out.emg_mv)
        act.append(out.activation)
        tau.append(out.torque_nm)
    return np.asarray(emg), np.asarray(act), np.asarray(tau)


def test_relaxed_wearer_gives_no_torque() -> None:
    _, _, tau = _run(RELAXED, 2.0)
    assert np.all(tau == 0.0)
    assert WEARER_PRESETS["relaxed"] is RELAXED


def test_burst_envelope() -> None:
    b = EmgBurst(centre_s=2.0, width_s=0.5, amplitude_mv=0.03)
    assert b.envelope_mv(2.0) == pytest.approx(0.03)
    assert b.envelope_mv(1.75) == 0.0 and b.envelope_mv(2.3) == 0.0
    np.testing.assert_allclose(b.envelope_mv(2.125), 0.03 * 0.5 * (1 + math.cos(2 * math.pi * 0.25)), rtol=1e-12)


def test_activation_is_first_order_with_rise_and_decay_constants() -> None:
    p = WearerParams(baseline_mv=0.05, emg_max_mv=0.05, activation_time_s=0.04, deactivation_time_s=0.08)
    # u = 1: one exact step of a' = (u - a) / tau_act from a = 0.
    _, out = wearer_step(p, WearerState(0.0), 0.0, DT)
    np.testing.assert_allclose(out.activation, 1 - math.exp(-DT / 0.04), rtol=1e-12)
    np.testing.assert_allclose(out.torque_nm, 10.0 * out.activation, rtol=1e-12)
    # u = 0 (relaxed) from a = 0.5 decays with the deactivation constant.
    _, out = wearer_step(RELAXED, WearerState(0.5), 0.0, DT)
    np.testing.assert_allclose(out.activation, 0.5 * math.exp(-DT / 0.08), rtol=1e-12)


def test_emg_is_clipped_to_full_activation() -> None:
    p = WearerParams(baseline_mv=1.0, emg_max_mv=0.05)
    _, act, tau = _run(p, 1.0)
    assert act.max() <= 1.0 and tau.max() <= p.max_torque_nm
    np.testing.assert_allclose(act[-1], 1.0, atol=1e-6)


def test_direction_flips_the_torque() -> None:
    flexor = WearerParams(bursts=PAPER_DISTURBANCE.bursts, direction=-1.0)
    _, _, tau = _run(flexor, 4.0)
    assert tau.min() < -1.0 and tau.max() <= 0.0


def test_paper_disturbance_bursts_near_2_and_3_s() -> None:
    emg, _, tau = _run(PAPER_DISTURBANCE, 4.0)
    t = np.arange(emg.size) * DT
    assert t[np.argmax(emg)] == pytest.approx(2.0, abs=0.01)
    np.testing.assert_allclose(emg.max() - PAPER_DISTURBANCE.baseline_mv, 0.03, rtol=1e-3)
    second = (t > 2.6) & (t < 3.4)
    np.testing.assert_allclose(emg[second].max() - PAPER_DISTURBANCE.baseline_mv, 0.02, rtol=1e-3)
    assert 2.0 < t[np.argmax(tau)] < 2.2  # the torque lags the EMG (activation dynamics)
    assert 5.0 < tau.max() < 7.0  # (0.032 / 0.05) * 10 N m
    assert tau[t < 1.5].max() < 0.5


def test_wearer_validation_names_the_field() -> None:
    with pytest.raises(ParameterError) as err:
        WearerParams(direction=0.5)
    assert err.value.field == "direction"
    with pytest.raises(ParameterError) as err:
        EmgBurst(centre_s=1.0, width_s=-1.0, amplitude_mv=0.01)
    assert err.value.field == "width_s"
    with pytest.raises(ParameterError) as err:
        WearerParams(emg_max_mv=0.0)
    assert err.value.field == "emg_max_mv"
