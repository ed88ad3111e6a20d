"""Friction near rest: the stick-slip model, the choice between it and the smooth one, the hold's band.

A joint with static friction stops and sticks short of its rest. Fitted with the smooth
friction ``A tanh(q'/eps)`` alone, such a leg's K and q_r moved to explain where it
stopped (on random legs: K up to 50 % off, q_r up to 0.8 rad).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from control_core.identification import IdentificationOptions, identify_pendulum, simulate_angles
from control_core.identification.fit import with_hold_friction_band
from control_core.identification.intervals import Z_95
from control_core.identification.refine import RefineResult
from control_core.pendulum.recorded import Segment, pendulum_trials
from control_core.plant import PlantState, plant_step
from control_core.subject import subject_preset
from control_core.validation import ParameterError
from sessions.reports.pendulum import analyse, options_for
from testbed.sensor_conditions import CONDITIONS, Leg, random_legs, recorded_test

TARGET_REL = {"J": 0.05, "tau_g": 0.05, "B": 0.05, "K": 0.05, "A": 0.20}


def _errors(params: dict[str, float], truth: dict[str, float]) -> dict[str, float]:
    out = {n: abs(params[n] / truth[n] - 1.0) for n in TARGET_REL}
    out["q_r"] = abs(params["q_r"] - truth["q_r"])
    return out


def _within_targets(errors: dict[str, float]) -> bool:
    return all(errors[n] <= TARGET_REL[n] for n in TARGET_REL) and errors["q_r"] <= 0.02


@pytest.fixture(scope="module")
def legs() -> list[Leg]:
    return random_legs(30, seed=1)


def test_the_stick_slip_model_matches_the_project_plant() -> None:
    plant = replace(subject_preset("A").plant(), stick_slip=True)
    torque = np.zeros(4000)
    torque[:300] = 4.0
    sim = simulate_angles(
        plant.paper_symbols(), -0.2, 0.0, torque, 0.001, substeps=4, stick_velocity_rad_s=plant.stick_velocity_rad_s
    )
    state, ref = PlantState(-0.2, 0.0), []
    for u in torque:
        ref.append(state.angle_rad)
        state = plant_step(plant, state, float(u), 0.0, 0.001, 4)
    np.testing.assert_allclose(sim, ref, atol=1e-12)
    assert np.all(np.diff(sim[-500:]) == 0.0)  # it has stuck
    smooth = simulate_angles(plant.paper_symbols(), -0.2, 0.0, torque, 0.001, substeps=4)
    assert np.ptp(smooth[-500:]) > 0.0  # the smooth model still creeps


def test_the_smooth_model_alone_misses_a_leg_that_sticks(legs: list[Leg]) -> None:
    leg = legs[4]
    record, _ = recorded_test(leg, CONDITIONS["friction"])
    trials = pendulum_trials(record.even_columns()[0])
    smooth = identify_pendulum(trials, options=replace(options_for(record, reflex=False), friction_model="smooth"))
    assert _errors(smooth.params, leg.plant.paper_symbols())["K"] > 0.15


@pytest.mark.parametrize(
    ("index", "condition", "model"),
    [
        # L04 with stick-slip friction: the smooth model alone gives K +24 % (above).
        (4, "friction", "stick-slip"),
        # The same leg with smooth friction keeps the smooth model.
        (4, "clean", "smooth"),
        # L05 under realistic sensors: started from the smooth fit's values alone, the
        # stick-slip fit stopped at K +16 % (0.526 mrad RMS) and came back without a
        # flag; from the regression it finds K +4 % (0.521 mrad).
        (5, "realistic", "stick-slip"),
    ],
    ids=["sticking", "smooth", "sticking-two-starts"],
)
def test_the_friction_that_fits_is_kept_and_the_values_are_within_the_targets(
    legs: list[Leg], index: int, condition: str, model: str
) -> None:
    leg = legs[index]
    record, _ = recorded_test(leg, CONDITIONS[condition])
    ident = analyse(record)["identification"]
    assert ident["friction_model"] == model
    errors = _errors(ident["params"], leg.plant.paper_symbols())
    assert _within_targets(errors), errors


def test_the_scale_a_sticking_hold_leaves_open_is_in_the_intervals(legs: list[Leg]) -> None:
    # Realistic sensors on L06: the holds set the scale 2.3 % low; before the band, the
    # intervals of J, tau_g, B and A missed the truth.
    leg = legs[6]
    record, _ = recorded_test(leg, CONDITIONS["realistic"])
    ident = analyse(record)["identification"]
    assert ident["friction_model"] == "stick-slip"
    truth = leg.plant.paper_symbols()
    for name in ("J", "tau_g", "A", "B", "K"):
        assert abs(ident["params"][name] - truth[name]) <= Z_95 * ident["std_errors"][name], name


def test_the_intervals_of_a_stick_slip_fit_do_not_rest_on_its_stepped_error() -> None:
    # L24 of seed 2 under realistic sensors: the stick-slip fit's own standard error of
    # q_r was below 0.1 mrad (its error is stepped in the values), the interval ± 11 mrad,
    # and q_r 28 mrad off: outside the target, with no flag.
    leg = random_legs(30, seed=2)[24]
    record, _ = recorded_test(leg, CONDITIONS["realistic"])
    ident = analyse(record)["identification"]
    assert ident["friction_model"] == "stick-slip"
    truth = leg.plant.paper_symbols()
    errors = _errors(ident["params"], truth)
    assert errors["q_r"] > 0.02  # still off: three trials on these sensors do not pin it down
    assert Z_95 * ident["std_errors"]["q_r"] > 0.02  # and the interval now says so
    assert any(flag.startswith("q_r uncertain") for flag in ident["flags"]), ident["flags"]


def test_the_hold_band_widens_every_scaled_value_by_the_friction_share() -> None:
    params = {"J": 0.3, "tau_g": 12.0, "A": 0.6, "B": 1.0, "K": 3.0, "q_r": -1.2}
    fit = RefineResult(
        params=params, std_errors={n: 0.0 for n in params}, vaf_percent=99.9, rms_error_rad=1e-4, n_samples=100, nfev=1
    )
    n = 50
    hold = Segment(
        kind="known-torque",
        t_s=np.arange(n) * 0.001,
        angle_rad=np.full(n, -0.3),
        velocity_rad_s=np.zeros(n),
        torque_nm=np.full(n, -10.0),
        flags=np.zeros(n, dtype=np.int64),
    )
    widened = with_hold_friction_band(fit, [hold]).std_errors
    for name in ("J", "tau_g", "A", "B", "K"):
        assert Z_95 * widened[name] == pytest.approx(0.06 * params[name]), name
    assert widened["q_r"] == 0.0  # an angle is not scaled


def test_an_unknown_friction_model_is_refused_by_name() -> None:
    with pytest.raises(ParameterError) as info:
        IdentificationOptions(friction_model="sticky")
    assert info.value.field == "friction_model"
    assert "either" in str(info.value)
