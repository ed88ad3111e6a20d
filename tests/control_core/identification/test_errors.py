"""Bad data are refused with their reason: never a wrong model silently accepted."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np
import pytest

from control_core.contract import SampleFlag
from control_core.identification import IdentificationError, IdentificationOptions, identify_pendulum
from control_core.pendulum import PendulumProtocol, PendulumSimConfig, simulate_pendulum
from control_core.pendulum.recorded import PendulumTrialData, Segment, pendulum_trials
from control_core.reflex import SPASTIC_REFLEX
from control_core.subject import SubjectParams, subject_preset

PLANT_A = subject_preset("A").plant()


@pytest.fixture(scope="module")
def good() -> PendulumTrialData:
    rec = simulate_pendulum(PendulumProtocol(trials=1), PendulumSimConfig(plant=PLANT_A))
    return pendulum_trials(rec.columns)[0]


@pytest.fixture(scope="module")
def spastic() -> list[PendulumTrialData]:
    rec = simulate_pendulum(PendulumProtocol(trials=1), PendulumSimConfig(plant=PLANT_A, reflex=SPASTIC_REFLEX))
    return pendulum_trials(rec.columns)


def _release(trial: PendulumTrialData, **changes: Any) -> PendulumTrialData:
    return replace(trial, release=replace(trial.release, **changes))


def _refused(trials: list[PendulumTrialData], match: str, options: IdentificationOptions | None = None) -> str:
    with pytest.raises(IdentificationError, match=match) as info:
        identify_pendulum(trials, options=options or IdentificationOptions())
    message = str(info.value)
    assert message.startswith("cannot identify: ")
    return message


def test_the_good_trial_is_accepted(good: PendulumTrialData) -> None:
    assert identify_pendulum([good]).vaf_percent > 99.9  # so each refusal below is due to its defect


def test_a_test_aborted_by_an_estop_is_refused() -> None:
    rec = simulate_pendulum(PendulumProtocol(trials=2), PendulumSimConfig(plant=PLANT_A, estop_at_s=3.0))
    trials = pendulum_trials(rec.columns)
    assert len(trials) == 1  # the second trial never started
    message = _refused(trials, "aborted by a safe stop")
    assert "trial 1" in message and "t = 3.000 s" in message


def test_a_swing_that_trips_the_range_of_motion_is_refused() -> None:
    protocol = PendulumProtocol(trials=1, swing_min_rad=-1.9)
    rec = simulate_pendulum(protocol, PendulumSimConfig(plant=PLANT_A))
    assert rec.outcome == "faulted"
    _refused(pendulum_trials(rec.columns), "aborted by a safe stop")


def test_a_swing_cut_short_by_a_mechanical_limit_is_refused(good: PendulumTrialData) -> None:
    clipped = _release(good, angle_rad=np.maximum(good.release.angle_rad, -1.95))
    options = IdentificationOptions(rom_min_rad=-1.95, rom_max_rad=0.1)
    message = _refused([clipped], "cut short by the range-of-motion limit", options)
    assert "-1.950" in message


def test_an_angle_at_the_encoder_limit_is_refused(good: PendulumTrialData) -> None:
    wrapped = _release(good, angle_rad=np.where(good.release.angle_rad < -2.0, -3.14, good.release.angle_rad))
    _refused([wrapped], "encoder's limit")


def test_a_flat_trace_is_refused(good: PendulumTrialData) -> None:
    _refused([_release(good, angle_rad=np.full(len(good.release), -1.54))], "flat trace")


def test_saturated_torque_is_refused() -> None:
    heavy = SubjectParams(code="H", body_mass_kg=110.0, height_m=1.95, stiffness_nm_rad=6.0).plant()
    # Holding this leg at -0.75 rad needs about 19 N m, above the 18 N m actuator.
    rec = simulate_pendulum(PendulumProtocol(trials=1, start_angle_rad=-0.75), PendulumSimConfig(plant=heavy))
    assert rec.outcome == "completed"
    _refused(pendulum_trials(rec.columns), "torque saturated in the known-torque segment")


def test_too_short_a_release_is_refused(good: PendulumTrialData) -> None:
    cut = 500
    seg = good.release
    short = replace(
        seg,
        t_s=seg.t_s[:cut],
        angle_rad=seg.angle_rad[:cut],
        velocity_rad_s=seg.velocity_rad_s[:cut],
        torque_nm=seg.torque_nm[:cut],
        flags=seg.flags[:cut],
    )
    _refused([replace(good, release=short)], "too short: 0.50 s")


def test_too_few_oscillations_are_refused(spastic: list[PendulumTrialData]) -> None:
    _refused(spastic, "too few oscillations to fit: .* 0 direction reversal")


def test_a_fit_with_too_low_a_vaf_is_refused(good: PendulumTrialData) -> None:
    # The encoder slips by 0.2 rad one second into the swing: no eq. 1 follows that.
    t = good.release.t_s
    slipped = _release(good, angle_rad=good.release.angle_rad + np.where(t > t[0] + 1.0, 0.2, 0.0))
    _refused([slipped], "accounts for only .* % of the angle's variance")


@pytest.mark.parametrize("slip_rad", [0.05, 0.1])
def test_a_fit_that_misses_the_recording_is_refused_though_its_vaf_passes(
    good: PendulumTrialData, slip_rad: float
) -> None:
    # A smaller slip: the fit bends every value to follow it and still accounts for
    # 99.7-99.9 % of the variance, with K 3.9 times or 0.7 times the truth.
    t = good.release.t_s
    slipped = _release(good, angle_rad=good.release.angle_rad + np.where(t > t[0] + 1.0, slip_rad, 0.0))
    _refused([slipped], r"misses the recorded angle by \d+\.\d mrad .* at most 5 mrad accepted")


def test_a_spastic_swing_fitted_as_passive_is_refused(spastic: list[PendulumTrialData]) -> None:
    # Allowed past the reversal check, passive eq. 1 cannot follow the braked swing: it
    # misses it by 21 mrad RMS (its VAF passes), and the fit is refused rather than reported.
    _refused(spastic, "misses the recorded angle by", IdentificationOptions(min_reversals=0))


@pytest.mark.parametrize(
    ("defect", "match"),
    [
        (lambda s: {"angle_rad": np.where(np.arange(len(s)) == 700, np.nan, s.angle_rad)}, "non-finite angle"),
        (lambda s: {"torque_nm": np.where(np.arange(len(s)) > 100, 0.5, 0.0)}, "not a free swing"),
        (lambda s: {"t_s": np.where(np.arange(len(s)) > 900, s.t_s + 0.004, s.t_s)}, "not evenly sampled"),
        (lambda s: {"flags": s.flags | np.where(np.arange(len(s)) == 50, int(SampleFlag.SAFE_STOP), 0)}, "safe stop"),
    ],
)
def test_damaged_samples_are_refused(
    good: PendulumTrialData, defect: Callable[[Segment], dict[str, np.ndarray]], match: str
) -> None:
    _refused([_release(good, **defect(good.release))], match)


def test_no_trial_and_no_scale_are_refused(good: PendulumTrialData) -> None:
    _refused([], "no pendulum trial")
    with pytest.raises(IdentificationError, match="anthropometric J is missing"):
        identify_pendulum([good], scale="anthropometric J")
    with pytest.raises(IdentificationError, match="no such segment"):
        identify_pendulum([good], scale="tracking session")
    no_torque = replace(good, known_torque=replace(good.release, kind="known-torque"))
    _refused([no_torque], "has no torque: it cannot fix the scale")
