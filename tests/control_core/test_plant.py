"""Subject parameters, the plant of paper eq. 1 and the measurement model."""

from __future__ import annotations

import math

import numpy as np
import pytest

from control_core.plant import (
    EncoderParams,
    MeasurementState,
    PlantParams,
    PlantState,
    measure_init,
    measure_step,
    plant_acceleration,
    plant_step,
    quantise,
    static_torque_nm,
)
from control_core.subject import SubjectParams, subject_preset
from control_core.validation import ParameterError

DT = 0.001

# --- subjects ---------------------------------------------------------------------------


def test_presets_follow_winters_table() -> None:
    a = subject_preset("A")
    length = 0.246 * 1.72
    j_shank = 0.061 * 58 * (0.735 * length) ** 2  # about 0.34 kg m^2
    tau_shank = 0.061 * 58 * 9.81 * 0.606 * length  # about 8.9 N m
    np.testing.assert_allclose(j_shank, 0.34, atol=0.01)
    np.testing.assert_allclose(tau_shank, 8.9, atol=0.1)
    plant = a.plant()
    np.testing.assert_allclose(plant.inertia_kgm2, j_shank + a.orthosis_inertia_kgm2, rtol=1e-12)
    np.testing.assert_allclose(
        plant.gravity_torque_nm, tau_shank + a.orthosis_mass_kg * a.orthosis_com_m * 9.81, rtol=1e-12
    )
    b = subject_preset("B").plant()
    assert b.inertia_kgm2 > plant.inertia_kgm2 and b.gravity_torque_nm > plant.gravity_torque_nm
    assert set(plant.paper_symbols()) == {"J", "tau_g", "A", "B", "K", "q_r"}


@pytest.mark.parametrize(
    ("overrides", "field"),
    [
        ({"inertia_override_kgm2": -0.1}, "inertia_override_kgm2"),
        ({"orthosis_inertia_kgm2": -0.1}, "orthosis_inertia_kgm2"),
        ({"body_mass_kg": math.nan}, "body_mass_kg"),
        ({"viscous_nm_s_rad": math.inf}, "viscous_nm_s_rad"),
        ({"rom_min_rad": 0.5, "rom_max_rad": 0.5}, "rom"),
        ({"rom_min_rad": 0.6, "rom_max_rad": -0.6}, "rom"),
        ({"code": " "}, "code"),
        ({"no_such_field": 1.0}, "no_such_field"),
    ],
)
def test_subject_validation_names_the_field(overrides: dict[str, float], field: str) -> None:
    with pytest.raises(ParameterError) as err:
        subject_preset("A").with_overrides(**overrides)
    assert err.value.field == field
    assert str(err.value).startswith(f"{field}: ")


def test_plant_validation_names_the_field() -> None:
    with pytest.raises(ParameterError) as err:
        PlantParams(inertia_kgm2=-1.0, gravity_torque_nm=10.0)
    assert err.value.field == "inertia_kgm2" and "positive" in err.value.reason
    with pytest.raises(ParameterError) as err:
        PlantParams(inertia_kgm2=0.3, gravity_torque_nm=math.nan)
    assert err.value.field == "gravity_torque_nm"


def test_unknown_subject_preset() -> None:
    with pytest.raises(ParameterError, match="unknown preset"):
        subject_preset("C")


def test_overrides_reach_the_plant() -> None:
    subj = SubjectParams(code="X", body_mass_kg=70, height_m=1.75, inertia_override_kgm2=0.5, stiffness_nm_rad=5.0)
    plant = subj.plant(coulomb_nm=0.0)
    assert plant.inertia_kgm2 == 0.5 and plant.stiffness_nm_rad == 5.0 and plant.coulomb_nm == 0.0


# --- plant ------------------------------------------------------------------------------


def test_one_substep_by_hand() -> None:
    p = PlantParams(
        inertia_kgm2=0.4,
        gravity_torque_nm=10.0,
        coulomb_nm=0.3,
        viscous_nm_s_rad=1.0,
        stiffness_nm_rad=3.0,
        rest_angle_rad=-1.4,
        coulomb_smoothing_rad_s=0.02,
    )
    q, qd, tau, tau_h = -0.5, 0.2, 5.0, 1.0
    acc = (-10 * math.cos(-0.5) - 0.3 * math.tanh(0.2 / 0.02) - 1.0 * 0.2 - 3.0 * (-0.5 + 1.4) + 5 + 1) / 0.4
    np.testing.assert_allclose(plant_acceleration(p, q, qd, tau, tau_h), acc, rtol=1e-12)
    new = plant_step(p, PlantState(q, qd), tau, tau_h, DT, substeps=1)
    qd1 = 0.2 + DT * acc  # semi-implicit Euler: velocity first, then position with it
    np.testing.assert_allclose(new, (q + DT * qd1, qd1), rtol=1e-12)


def test_actuator_torque_is_saturated_in_the_plant() -> None:
    p = subject_preset("A").plant()
    s = PlantState(-0.8, 0.0)
    assert plant_step(p, s, 500.0, 0.0, DT) == plant_step(p, s, 18.0, 0.0, DT)
    assert plant_step(p, s, -500.0, 0.0, DT) == plant_step(p, s, -18.0, 0.0, DT)


def _energy(p: PlantParams, s: PlantState) -> float:
    return 0.5 * p.inertia_kgm2 * s.velocity_rad_s**2 + 0.5 * p.stiffness_nm_rad * (s.angle_rad - p.rest_angle_rad) ** 2


def test_conservative_oscillator_keeps_its_energy() -> None:
    p = PlantParams(
        inertia_kgm2=0.4,
        gravity_torque_nm=0.0,
        coulomb_nm=0.0,
        viscous_nm_s_rad=0.0,
        stiffness_nm_rad=3.0,
        rest_angle_rad=-1.0,
    )
    s = PlantState(-0.5, 0.0)
    e0 = _energy(p, s)
    energies = []
    for _ in range(10_000):
        s = plant_step(p, s, 0.0, 0.0, DT)
        energies.append(_energy(p, s))
    np.testing.assert_allclose(energies, e0, rtol=1e-3)  # symplectic Euler: bounded energy error


def test_friction_dissipates_energy() -> None:
    p = PlantParams(
        inertia_kgm2=0.4,
        gravity_torque_nm=0.0,
        coulomb_nm=0.3,
        viscous_nm_s_rad=1.0,
        stiffness_nm_rad=3.0,
        rest_angle_rad=-1.0,
    )
    s = PlantState(-0.5, 0.0)
    energies = [_energy(p, s)]
    for _ in range(5000):
        s = plant_step(p, s, 0.0, 0.0, DT)
        energies.append(_energy(p, s))
    e = np.asarray(energies)
    assert np.all(np.diff(e) <= 1e-9 * e[0])  # never gains energy (up to rounding)
    assert e[-1] < 0.01 * e[0]


def test_released_leg_settles_at_static_equilibrium() -> None:
    p = subject_preset("A").plant()
    s = PlantState(0.0, 0.0)
    for _ in range(20_000):
        s = plant_step(p, s, 0.0, 0.0, DT)
    assert abs(s.velocity_rad_s) < 1e-3
    # At rest gravity and stiffness balance up to the Coulomb band.
    assert abs(static_torque_nm(p, s.angle_rad)) <= p.coulomb_nm + 1e-6
    assert -math.pi / 2 - 0.1 < s.angle_rad < p.rest_angle_rad + 0.5


def test_smooth_coulomb_does_not_chatter_at_rest() -> None:
    p = subject_preset("A").plant()
    q0 = -0.8
    hold = static_torque_nm(p, q0)
    for extra in (0.0, 0.1, -0.2):  # net torque below the Coulomb level of 0.3 N m
        s = PlantState(q0, 0.0)
        velocities = []
        for _ in range(2000):
            s = plant_step(p, s, hold + extra, 0.0, DT)
            velocities.append(s.velocity_rad_s)
        v = np.asarray(velocities)
        sign_changes = int(np.count_nonzero(np.diff(np.sign(v[np.abs(v) > 1e-12])) != 0))
        assert sign_changes <= 2
        assert np.max(np.abs(v)) < 0.05  # creeps at most (tanh model), no oscillation


def test_stick_slip_holds_below_coulomb_level_and_slips_above() -> None:
    p = subject_preset("A").plant(stick_slip=True)
    q0 = -0.8
    hold = static_torque_nm(p, q0)
    s = PlantState(q0, 0.0)
    for _ in range(1000):
        s = plant_step(p, s, hold + 0.25, 0.0, DT)  # 0.25 < A = 0.3
    assert s == PlantState(q0, 0.0)
    s = PlantState(q0, 0.0)
    for _ in range(200):
        s = plant_step(p, s, hold + 0.6, 0.0, DT)
    assert s.angle_rad > q0 + 1e-3 and s.velocity_rad_s > 0


def test_stick_slip_motion_stops_without_chatter() -> None:
    p = subject_preset("A").plant(stick_slip=True)
    q0 = -0.8
    s = PlantState(q0, 0.3)
    hold = static_torque_nm(p, q0)
    velocities = []
    for _ in range(3000):
        s = plant_step(p, s, hold, 0.0, DT)
        velocities.append(s.velocity_rad_s)
    v = np.asarray(velocities)
    assert v[-1] == 0.0
    assert int(np.count_nonzero(np.diff(np.sign(v)) < 0)) <= 1


# --- measurement ------------------------------------------------------------------------


def test_encoder_quantisation() -> None:
    enc = EncoderParams(counts_per_rev=16384)
    res = 2 * math.pi / 16384
    np.testing.assert_allclose(enc.resolution_rad, res, rtol=1e-15)
    for q in np.linspace(-1.7, 0.1, 101):
        qq = quantise(enc, float(q))
        assert abs(qq - q) <= res / 2 + 1e-15
        np.testing.assert_allclose(qq / res, round(qq / res), atol=1e-9)
    assert quantise(EncoderParams(counts_per_rev=0), 0.123456789) == 0.123456789
    assert quantise(enc, 0.4 * res) == 0.0 and quantise(enc, 0.6 * res) == pytest.approx(res)


def test_velocity_is_backward_difference_of_counts() -> None:
    enc = EncoderParams(counts_per_rev=16384)
    res = enc.resolution_rad
    state = measure_init(enc, 0.0)
    state, m = measure_step(enc, state, 3 * res + 1e-6, DT)
    assert m.angle_rad == pytest.approx(3 * res)
    np.testing.assert_allclose(m.velocity_rad_s, 3 * res / DT, rtol=1e-12)
    state, m = measure_step(enc, state, 3 * res, DT)
    assert m.velocity_rad_s == 0.0


def test_velocity_low_pass() -> None:
    enc = EncoderParams(counts_per_rev=0, velocity_cutoff_hz=50.0)
    alpha = DT / (DT + 1 / (2 * math.pi * 50.0))
    _, m = measure_step(enc, MeasurementState(0.0, 0.0), 0.001, DT)
    np.testing.assert_allclose(m.velocity_rad_s, alpha * 1.0, rtol=1e-12)


def test_encoder_validation() -> None:
    with pytest.raises(ParameterError) as err:
        EncoderParams(counts_per_rev=-1)
    assert err.value.field == "counts_per_rev"
