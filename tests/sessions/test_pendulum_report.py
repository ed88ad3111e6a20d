"""The pendulum analysis behind the API: gap filling, the automatic reflex fit, proposed overrides."""

from __future__ import annotations

import numpy as np
import pytest

from control_core.pendulum.protocol import PendulumProtocol
from control_core.pendulum.simulate import PendulumSimConfig, simulate_pendulum
from control_core.reflex import SPASTIC_REFLEX
from control_core.subject import subject_preset
from sessions.reports.pendulum import PendulumRecord, analyse, fill_skipped_ticks, out_of_range

SUBJECT = subject_preset("A")
PROTOCOL = PendulumProtocol(trials=1, hold_s=0.5, min_release_s=2.0, max_release_s=5.0)


def _record(**config: object) -> PendulumRecord:
    rec = simulate_pendulum(PROTOCOL, PendulumSimConfig(plant=SUBJECT.plant(), **config))  # type: ignore[arg-type]
    return PendulumRecord({"pendulum": PROTOCOL.to_dict(), "subject": SUBJECT.to_dict()}, rec.columns)


def test_short_gaps_are_filled_on_the_grid_and_long_ones_left() -> None:
    t = np.array([0.0, 0.001, 0.002, 0.006, 0.007])
    cols = {"t_s": t, "q_rad": np.array([0.0, 1.0, 2.0, 6.0, 7.0]), "flags": np.array([1, 1, 2, 3, 3])}
    out, filled = fill_skipped_ticks(cols, 0.001)
    assert filled == 3
    np.testing.assert_allclose(out["t_s"], np.arange(8) * 0.001)
    np.testing.assert_allclose(out["q_rad"], np.arange(8.0))
    assert out["flags"].tolist() == [1, 1, 2, 2, 2, 2, 3, 3]
    long_gap = {**cols, "t_s": np.array([0.0, 0.001, 0.002, 0.050, 0.051])}
    same, none = fill_skipped_ticks(long_gap, 0.001)
    assert none == 0 and same["t_s"].tolist() == long_gap["t_s"].tolist()


def test_auto_fits_the_reflex_when_the_passive_model_is_refused() -> None:
    result = analyse(_record(reflex=SPASTIC_REFLEX), reflex=None)
    assert result["reflex_fitted"]
    params = result["identification"]["params"]
    assert params["reflex_threshold"] == pytest.approx(SPASTIC_REFLEX.threshold_rad_s, abs=0.1)
    assert result["indices"][0]["indices"]["r2"] < 1.2
    proposed = result["proposed_overrides"]
    assert proposed["stiffness_nm_rad"] == pytest.approx(params["K"])
    assert out_of_range(proposed) == []
    assert out_of_range({**proposed, "stiffness_nm_rad": 80.0}) == ["stiffness_nm_rad = 80 is outside [0, 50]"]
