"""The model's loops give the same angles compiled (numba) and as plain Python (no numba installed)."""

from __future__ import annotations

import numpy as np
import pytest

from control_core.identification import simulator
from control_core.identification.model import simulate_angles
from control_core.reflex import SPASTIC_REFLEX

PARAMS = {
    "J": 0.35,
    "tau_g": 20.0,
    "A": 0.3,
    "B": 1.0,
    "K": 3.0,
    "q_r": -1.4,
    "reflex_gain": 6.0,
    "reflex_threshold": 0.6,
}


@pytest.mark.parametrize(
    ("reflex", "stick_velocity_rad_s"),
    [(None, 0.0), (SPASTIC_REFLEX, 0.0), (None, 0.005), (SPASTIC_REFLEX, 0.005)],
    ids=["passive", "reflex", "passive-stick-slip", "reflex-stick-slip"],
)
def test_compiled_and_python_loops_agree(
    monkeypatch: pytest.MonkeyPatch, reflex: object, stick_velocity_rad_s: float
) -> None:
    torque = np.concatenate([np.full(500, 2.0), np.zeros(4500)])
    kwargs = {"substeps": 2, "reflex": reflex, "stick_velocity_rad_s": stick_velocity_rad_s}
    assert simulator._compiled_loop() is not None  # numba is installed with the identify extra
    compiled = simulate_angles(PARAMS, -0.2, 0.0, torque, 0.001, **kwargs)  # type: ignore[arg-type]
    monkeypatch.setattr(simulator, "_compiled", False)
    assert simulator._compiled_loop() is None
    python = simulate_angles(PARAMS, -0.2, 0.0, torque, 0.001, **kwargs)  # type: ignore[arg-type]
    np.testing.assert_allclose(compiled, python, rtol=0, atol=1e-12)
    assert np.ptp(python) > 0.5  # the leg swings


def test_a_diverging_candidate_is_cut_at_the_same_sample() -> None:
    wild = {**PARAMS, "J": 1e-3, "K": 0.0, "tau_g": 200.0, "B": 0.0}
    out = simulate_angles(wild, -0.2, 50.0, np.full(3000, 200.0), 0.001, substeps=1)
    cut = np.flatnonzero(out == 1e3)
    assert cut.size and np.all(out[cut[0] :] == 1e3)
