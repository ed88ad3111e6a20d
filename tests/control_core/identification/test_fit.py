"""Identification of eq. 1: regression, refinement, scale sources, reflex fit."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest

from control_core.controllers import controller_preset
from control_core.identification import (
    IdentificationOptions,
    IdentificationResult,
    identify_pendulum,
    identify_tracking,
    rows_from_simulation,
    simulate_angles,
    tracking,
)
from control_core.identification.errors import IdentificationCancelledError
from control_core.identification.model import PARAM_NAMES
from control_core.identification.refine import _Problem, make_windows
from control_core.identification.regression import regress
from control_core.pendulum import PendulumProtocol, PendulumSimConfig, simulate_pendulum
from control_core.pendulum.recorded import PendulumTrialData, columns_from_rows, pendulum_trials, segment_from_columns
from control_core.plant import EncoderParams, PlantParams, PlantState, plant_step
from control_core.reflex import SPASTIC_REFLEX, reflex_init, reflex_step
from control_core.simulate import simulate
from control_core.subject import subject_preset
from control_core.trajectories import FadeIn, Sine
from control_core.validation import ParameterError

PLANT_A = subject_preset("A").plant()
PLANT_B = subject_preset("B").plant()


def truth(plant: PlantParams) -> dict[str, float]:
    return plant.paper_symbols()


def assert_close(params: dict[str, float], plant: PlantParams, rel: float, rel_a: float, q_r_rad: float) -> None:
    t = truth(plant)
    for name in ("J", "tau_g", "B", "K"):
        assert params[name] == pytest.approx(t[name], rel=rel), name
    assert params["A"] == pytest.approx(t["A"], rel=rel_a)
    assert params["q_r"] == pytest.approx(t["q_r"], abs=q_r_rad)


@pytest.fixture(scope="module")
def trials_a() -> list[PendulumTrialData]:
    rec = simulate_pendulum(PendulumProtocol(trials=2), PendulumSimConfig(plant=PLANT_A))
    return pendulum_trials(rec.columns)


@pytest.fixture(scope="module")
def tracking_b() -> dict[str, np.ndarray]:
    traj = FadeIn(Sine(centre_rad=-0.8, amplitude_rad=0.5, period_s=1.5, duration_s=8.0), start_angle_rad=-0.8)
    result = simulate(PLANT_B, controller_preset("pid"), traj)
    return columns_from_rows(rows_from_simulation(result))


@pytest.fixture(scope="module")
def tracking_b_realistic() -> dict[str, np.ndarray]:
    """The same session on the AK encoder (16470 counts per turn), its angle read with 0.5 mrad of noise."""
    traj = FadeIn(Sine(centre_rad=-0.8, amplitude_rad=0.5, period_s=1.5, duration_s=8.0), start_angle_rad=-0.8)
    result = simulate(PLANT_B, controller_preset("pid"), traj, encoder=EncoderParams(counts_per_rev=16470))
    columns = columns_from_rows(rows_from_simulation(result))
    noise = np.random.default_rng(1).normal(0.0, 0.0005, len(columns["q_rad"]))
    return {**columns, "q_rad": np.asarray(columns["q_rad"]) + noise}


def test_regression_recovers_exact_parameters_from_exact_data() -> None:
    # No encoder quantisation, no noise, a finely integrated truth. The default filter
    # window (51 ms) is sized for quantised angles; on exact data a short one removes
    # its smoothing bias, leaving the friction's 1 ms switch at each reversal as the
    # only model mismatch.
    config = PendulumSimConfig(plant=PLANT_A, encoder=EncoderParams(counts_per_rev=0), substeps=20)
    trials = pendulum_trials(simulate_pendulum(PendulumProtocol(trials=1), config).columns)
    options = IdentificationOptions(refine=False, sg_window_s=0.021, sg_polyorder=4)
    fit = identify_pendulum(trials, options=options)
    assert fit.nfev == 0 and fit.regression == pytest.approx(fit.params)
    assert_close(fit.params, PLANT_A, rel=5e-4, rel_a=5e-3, q_r_rad=1e-4)


def test_least_squares_recovers_the_parameters_through_the_encoder(trials_a: list[PendulumTrialData]) -> None:
    fit = identify_pendulum(trials_a)
    assert fit.scale_source == "known-torque segment"
    assert_close(fit.params, PLANT_A, rel=0.01, rel_a=0.02, q_r_rad=0.005)
    assert fit.vaf_percent > 99.9
    assert fit.n_segments == 4 and fit.n_samples > 4000 and fit.nfev > 0
    for name in ("J", "tau_g", "A", "B", "K", "q_r"):
        se = fit.std_errors[name]
        assert se is not None and 0.0 < se < math.inf
        assert abs(fit.params[name] - truth(PLANT_A)[name]) <= 1.96 * se, name
    assert fit.flags == []  # every interval is narrow enough to trust the value
    # The refinement improves on the regression where the regression is weakest.
    assert abs(fit.params["K"] - PLANT_A.stiffness_nm_rad) < abs(fit.regression["K"] - PLANT_A.stiffness_nm_rad)


def test_a_free_swing_alone_fixes_the_model_only_relative_to_j(trials_a: list[PendulumTrialData]) -> None:
    options = IdentificationOptions()
    releases = [t.release for t in trials_a]
    from control_core.identification import IdentificationError

    with pytest.raises(IdentificationError, match="only relative to J"):
        regress(releases, 0.001, options)
    with pytest.raises(IdentificationError, match="no recorded hold"):
        identify_pendulum([replace(t, known_torque=None) for t in trials_a])
    # With a J held fixed, every other parameter keeps its ratio to J.
    wrong_j = 1.1 * PLANT_A.inertia_kgm2
    fit = identify_pendulum(trials_a, inertia_kgm2=wrong_j)
    assert fit.scale_source == "anthropometric J"
    assert fit.params["J"] == wrong_j and fit.std_errors["J"] is None
    t = truth(PLANT_A)
    for name in ("tau_g", "A", "B", "K"):
        assert fit.params[name] / fit.params["J"] == pytest.approx(t[name] / t["J"], rel=0.02), name
    assert fit.params["q_r"] == pytest.approx(t["q_r"], abs=0.005)


def test_identification_from_a_tracking_session_alone(tracking_b: dict[str, np.ndarray]) -> None:
    fit = identify_tracking(tracking_b)
    assert fit.scale_source == "tracking session"
    assert_close(fit.params, PLANT_B, rel=0.01, rel_a=0.03, q_r_rad=0.01)
    rows = list(zip(*(tracking_b[name].tolist() for name in tracking_b), strict=True))
    assert identify_tracking(rows).params == pytest.approx(fit.params)


def acting_late(columns: dict[str, np.ndarray], ticks: int) -> dict[str, np.ndarray]:
    """The session as recorded by a device whose torque acts ``ticks`` after it is written: the
    written torque column leads the one the leg received by ``ticks``."""
    out = {name: np.asarray(col)[: len(col) - ticks].copy() for name, col in columns.items()}
    out["tau_nm"] = np.asarray(columns["tau_nm"])[ticks:].copy()
    return out


@pytest.mark.parametrize("ticks", [0, 2, 5])
def test_the_delay_of_a_tracking_session_is_estimated(tracking_b: dict[str, np.ndarray], ticks: int) -> None:
    found = identify_tracking(acting_late(tracking_b, ticks), actuator_delay_ticks=None)
    assert (found.actuator_delay_ticks, found.delay_estimated) == (ticks, True)
    assert_close(found.params, PLANT_B, rel=0.01, rel_a=0.03, q_r_rad=0.01)


def test_the_sparse_jacobian_of_many_windows_is_the_dense_one(tracking_b: dict[str, np.ndarray]) -> None:
    # Windows beyond the model's parameters are solved with the sparse form (lsmr): a
    # two-minute session's fit took 44 s with the dense exact step, 11 s so.
    options = IdentificationOptions(tracking_window_s=0.5)
    segment = segment_from_columns(tracking_b, "tracking")
    windows = make_windows([segment], 0.001, options)
    start = subject_preset("B").plant().paper_symbols()
    problem = _Problem({n: start[n] for n in PARAM_NAMES}, list(PARAM_NAMES), windows, 0.001, options)
    assert len(windows) > len(PARAM_NAMES)
    x = problem.x0()
    np.testing.assert_array_equal(problem.sparse_jacobian(x).toarray(), problem.jacobian(x))


def test_a_fit_asked_to_stop_stops_at_its_next_simulation(tracking_b: dict[str, np.ndarray]) -> None:
    asked: list[bool] = []

    def cancelled() -> bool:
        asked.append(len(asked) >= 5)
        return asked[-1]

    with pytest.raises(IdentificationCancelledError):
        identify_tracking(tracking_b, actuator_delay_ticks=None, cancelled=cancelled)
    assert asked == [False] * 5 + [True]  # asked before every simulation, and nothing after the stop


def test_the_delay_search_stops_once_the_fit_gets_worse(
    tracking_b: dict[str, np.ndarray], monkeypatch: pytest.MonkeyPatch
) -> None:
    fitted: list[int] = []
    fit = tracking._fit

    def counted(
        columns: dict[str, np.ndarray], delay: int, options: IdentificationOptions, cancelled: object = None
    ) -> IdentificationResult:
        fitted.append(delay)
        return fit(columns, delay, options)

    monkeypatch.setattr(tracking, "_fit", counted)
    assert identify_tracking(tracking_b, actuator_delay_ticks=None).actuator_delay_ticks == 0
    assert fitted == [0, 1, 2]  # not the 11 delays up to MAX_DELAY_TICKS


def test_a_delay_estimated_on_a_noisy_coarse_encoder(tracking_b_realistic: dict[str, np.ndarray]) -> None:
    # Told nothing (0 assumed) on a leg driven 2 ms late, q_r and B came out off (0.02-0.04 rad, 5.6 %).
    late = acting_late(tracking_b_realistic, 2)
    assumed = identify_tracking(late)
    found = identify_tracking(late, actuator_delay_ticks=None)
    assert (assumed.actuator_delay_ticks, assumed.delay_estimated) == (0, False)
    assert found.actuator_delay_ticks == 2
    t = truth(PLANT_B)
    for name in ("B", "K", "q_r"):
        assert abs(found.params[name] - t[name]) < abs(assumed.params[name] - t[name]), name


def test_a_tracking_session_can_fix_the_scale_of_free_swings(tracking_b: dict[str, np.ndarray]) -> None:
    rec = simulate_pendulum(PendulumProtocol(trials=1), PendulumSimConfig(plant=PLANT_B))
    tracking = segment_from_columns(tracking_b, "tracking")
    fit = identify_pendulum(pendulum_trials(rec.columns), tracking=tracking)
    assert fit.scale_source == "tracking session"
    assert_close(fit.params, PLANT_B, rel=0.01, rel_a=0.03, q_r_rad=0.01)


def test_reflex_gain_and_threshold_are_identified_on_a_spastic_swing() -> None:
    rec = simulate_pendulum(PendulumProtocol(trials=1), PendulumSimConfig(plant=PLANT_A, reflex=SPASTIC_REFLEX))
    trials = pendulum_trials(rec.columns)
    fit = identify_pendulum(trials, options=IdentificationOptions(fit_reflex=True))
    assert fit.has_reflex
    assert fit.params["reflex_gain"] == pytest.approx(SPASTIC_REFLEX.gain_nm_s_rad, rel=0.05)
    assert fit.params["reflex_threshold"] == pytest.approx(SPASTIC_REFLEX.threshold_rad_s, abs=0.05)
    assert_close(fit.params, PLANT_A, rel=0.03, rel_a=0.05, q_r_rad=0.01)
    reflex = fit.reflex(SPASTIC_REFLEX)
    assert reflex is not None and reflex.delay_s == SPASTIC_REFLEX.delay_s


def test_the_model_simulator_matches_the_project_plant_and_reflex() -> None:
    # simulate_angles inlines the reflex; a loop over plant_step and reflex_step is the reference.
    plant = replace(PLANT_A, coulomb_smoothing_rad_s=0.02)
    params = {**truth(plant), "reflex_gain": 6.0, "reflex_threshold": 0.6}
    torque = np.zeros(3000)
    torque[:200] = 3.0
    sim = simulate_angles(params, -0.2, 0.0, torque, 0.001, substeps=4, reflex=SPASTIC_REFLEX)
    state, rstate, ref = PlantState(-0.2, 0.0), reflex_init(SPASTIC_REFLEX, 0.001), []
    for u in torque:
        ref.append(state.angle_rad)
        rstate, tau_r = reflex_step(SPASTIC_REFLEX, rstate, state.angle_rad, state.velocity_rad_s, 0.001)
        state = plant_step(plant, state, float(u), tau_r, 0.001, 4)
    np.testing.assert_allclose(sim, ref, atol=1e-12)
    passive = simulate_angles(truth(plant), -0.2, 0.0, torque, 0.001, substeps=4)
    assert np.max(np.abs(passive - sim)) > 0.05  # the reflex matters on this swing


def test_result_forms(trials_a: list[PendulumTrialData]) -> None:
    fit = identify_pendulum(trials_a[:1])
    data = json.loads(json.dumps(fit.to_dict()))
    assert data["scale_source"] == "known-torque segment"
    assert data["units"]["B"] == "N m s/rad"
    assert set(data["params"]) == {"J", "tau_g", "A", "B", "K", "q_r"}
    plant = fit.plant(PLANT_A)
    assert plant.stiffness_nm_rad == fit.params["K"] and plant.torque_limit_nm == PLANT_A.torque_limit_nm
    assert fit.reflex(SPASTIC_REFLEX) is None
    with pytest.raises(ParameterError) as info:
        IdentificationResult(params=fit.params, std_errors={}, vaf_percent=99.0, scale_source="guess", n_samples=1)
    assert info.value.field == "scale_source"


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"sg_polyorder": 1}, "sg_polyorder"),
        ({"substeps": 0}, "substeps"),
        ({"min_reversals": -1}, "min_reversals"),
        ({"min_vaf_percent": 120.0}, "min_vaf_percent"),
        ({"rom_min_rad": 0.0, "rom_max_rad": -1.0}, "rom_min_rad"),
    ],
)
def test_bad_options_name_their_field(changes: dict[str, float], field: str) -> None:
    with pytest.raises(ParameterError) as info:
        IdentificationOptions(**changes)  # type: ignore[arg-type]
    assert info.value.field == field


def test_reversals_required_depend_on_the_model() -> None:
    assert IdentificationOptions().reversals_required == 1
    assert IdentificationOptions(fit_reflex=True).reversals_required == 0
    assert IdentificationOptions(min_reversals=3, fit_reflex=True).reversals_required == 3
    assert math.isfinite(IdentificationOptions().min_vaf_percent)
