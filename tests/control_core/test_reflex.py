"""The velocity-threshold stretch reflex (spastic wearer model)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from control_core.reflex import (
    REFLEX_PRESETS,
    RELAXED_REFLEX,
    SPASTIC_REFLEX,
    ReflexParams,
    reflex_init,
    reflex_preset,
    reflex_step,
)
from control_core.validation import ParameterError

DT = 0.001


def _run(params: ReflexParams, velocities: list[float]) -> np.ndarray:
    state = reflex_init(params, DT)
    out = []
    for v in velocities:
        state, tau = reflex_step(params, state, -1.0, v, DT)
        out.append(tau)
    return np.asarray(out)


def test_relaxed_reflex_gives_no_torque_at_any_speed() -> None:
    torque = _run(RELAXED_REFLEX, [-8.0, -3.0, 0.0, 3.0] * 50)
    assert np.all(torque == 0.0)
    assert not RELAXED_REFLEX.active
    assert SPASTIC_REFLEX.active


def test_delay_line_holds_the_torque_back_by_exactly_the_delay() -> None:
    params = ReflexParams(gain_nm_s_rad=2.0, threshold_rad_s=0.5, delay_s=0.03, activation_time_s=0.0)
    assert params.delay_ticks(DT) == 30
    torque = _run(params, [-1.5] * 100)  # flexion at 1.5 rad/s stretches the quadriceps
    assert np.all(torque[:30] == 0.0)
    # After the delay: gain * (1.5 - 0.5) = 2 N m, towards extension (+).
    np.testing.assert_allclose(torque[30:], 2.0)


def test_first_order_activation_reaches_63_percent_after_one_time_constant() -> None:
    params = ReflexParams(gain_nm_s_rad=1.0, threshold_rad_s=0.0, delay_s=0.0, activation_time_s=0.05)
    torque = _run(params, [-4.0] * 200)
    # Exact first-order step: a_k = 4 (1 - exp(-k dt / tau)), k counted from the first tick.
    k = round(0.05 / DT)
    assert torque[k - 1] == pytest.approx(4.0 * (1.0 - math.exp(-1.0)), rel=1e-9)
    assert torque[-1] == pytest.approx(4.0, rel=0.02)


def test_no_torque_below_threshold_or_while_extending() -> None:
    params = ReflexParams(gain_nm_s_rad=5.0, threshold_rad_s=1.0, delay_s=0.0, activation_time_s=0.0)
    assert np.all(_run(params, [-0.99] * 20) == 0.0)
    assert np.all(_run(params, [3.0] * 20) == 0.0)  # q' > 0: extensors shorten
    assert _run(params, [-1.2])[0] == pytest.approx(1.0)


def test_torque_is_capped_at_the_muscle_strength() -> None:
    params = ReflexParams(
        gain_nm_s_rad=10.0, threshold_rad_s=0.0, delay_s=0.0, activation_time_s=0.0, max_torque_nm=7.0
    )
    assert _run(params, [-5.0])[0] == 7.0


def test_step_is_pure() -> None:
    params = SPASTIC_REFLEX
    state = reflex_init(params, DT)
    for v in (-2.0, -3.0, -1.0):
        state, _ = reflex_step(params, state, -1.0, v, DT)
    first = reflex_step(params, state, -1.0, -2.5, DT)
    second = reflex_step(params, state, -1.0, -2.5, DT)
    assert first == second


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"gain_nm_s_rad": -1.0}, "gain_nm_s_rad"),
        ({"threshold_rad_s": -0.1}, "threshold_rad_s"),
        ({"delay_s": 0.8}, "delay_s"),
        ({"activation_time_s": math.nan}, "activation_time_s"),
        ({"max_torque_nm": 0.0}, "max_torque_nm"),
    ],
)
def test_bad_parameters_name_their_field(changes: dict[str, float], field: str) -> None:
    with pytest.raises(ParameterError) as info:
        ReflexParams(**changes)
    assert info.value.field == field


def test_presets() -> None:
    assert set(REFLEX_PRESETS) == {"relaxed", "spastic"}
    assert reflex_preset("spastic") is SPASTIC_REFLEX
    with pytest.raises(ParameterError, match="unknown preset"):
        reflex_preset("clonus")
