"""The pendulum analysis behind the API: gap filling, the automatic reflex fit, proposed overrides."""

from __future__ import annotations

import numpy as np
import pytest

from control_core.identification import IdentificationError
from control_core.pendulum.protocol import PendulumPhase, PendulumProtocol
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


def test_each_short_gap_is_filled_even_beside_a_long_one() -> None:
    t = np.array([0.0, 0.001, 0.004, 0.005, 0.040, 0.041])
    cols = {"t_s": t, "q_rad": t * 1000.0, "tick": np.array([0, 1, 4, 5, 40, 41])}
    out, filled = fill_skipped_ticks(cols, 0.001)
    assert filled == 2
    np.testing.assert_allclose(out["t_s"], [0.0, 0.001, 0.002, 0.003, 0.004, 0.005, 0.040, 0.041])
    np.testing.assert_allclose(out["q_rad"], [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 40.0, 41.0])
    assert out["tick"].tolist() == [0, 1, 2, 3, 4, 5, 40, 41]


def test_a_long_gap_leaves_out_its_trial_only_and_short_gaps_elsewhere_are_filled() -> None:
    # The stalls seen on can-emulated: 19-24 ticks lost in a lift or a hold, a few in a release.
    protocol = PendulumProtocol(trials=3, hold_s=0.5, min_release_s=2.0, max_release_s=5.0)
    rec = simulate_pendulum(protocol, PendulumSimConfig(plant=SUBJECT.plant()))
    keep = np.ones(len(rec), dtype=bool)

    def drop(trial: int, phase: PendulumPhase, ticks: int) -> None:
        where = np.flatnonzero((rec.trial == trial) & (rec.phase == phase))
        keep[where[100 : 100 + ticks]] = False

    drop(0, PendulumPhase.RELEASE, 5)
    drop(1, PendulumPhase.HOLD, 24)
    drop(2, PendulumPhase.LIFT, 19)
    columns = {k: v[keep] for k, v in rec.columns.items()}
    record = PendulumRecord({"pendulum": protocol.to_dict(), "subject": SUBJECT.to_dict()}, columns)
    result = analyse(record, reflex=False)
    assert result["trials"] == [1, 3]
    assert result["left_out"] == ["trial 2: 24 ticks missing in its hold (at most 10 are filled)"]
    assert result["filled_samples"] == 5
    truth = SUBJECT.plant().paper_symbols()
    assert result["identification"]["params"]["K"] == pytest.approx(truth["K"], rel=0.05)
    with pytest.raises(IdentificationError, match="uneven sampling in trial 2: 24 ticks missing in its hold"):
        analyse(record, reflex=False, trials=[2])
