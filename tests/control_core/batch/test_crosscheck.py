"""The batch simulator against the scalar reference: same angle at every step, both back ends."""

from __future__ import annotations

import math
from dataclasses import replace
from typing import NamedTuple

import numpy as np
import numpy.typing as npt
import pytest

from control_core.batch import REASON_NAMES, BatchCase, NonIdealities, numba_available, simulate_batch
from control_core.controllers import CONTROLLER_KINDS, controller_preset, initial_state, step_function
from control_core.plant import EncoderParams, PlantState, measure_init, measure_step, plant_step
from control_core.safety import SafetyLimits, SafetySupervisor
from control_core.simulate import simulate
from control_core.subject import subject_preset
from control_core.trajectories import BaseTrajectory, FadeIn, Hold, MinimumJerk, SafetyStep, Sine
from control_core.wearer import PAPER_DISTURBANCE, RELAXED, WearerState, wearer_step

BACKENDS = ["numpy", pytest.param("numba", marks=pytest.mark.skipif(not numba_available(), reason="no numba"))]
DURATION_S = 3.0
TOLERANCE_RAD = 1e-9


def _matrix() -> list[BatchCase]:
    cases = []
    for kind in CONTROLLER_KINDS:
        for subject in ("A", "B"):
            for traj in (Sine(duration_s=DURATION_S), SafetyStep(duration_s=DURATION_S)):
                for wearer in (RELAXED, PAPER_DISTURBANCE):
                    for stick in (False, True):
                        plant = subject_preset(subject).plant(stick_slip=stick)
                        ctrl = controller_preset(kind, "default" if subject == "A" else "paper")
                        v0 = traj.velocity(0.0)
                        cases.append(BatchCase(plant, ctrl, traj, wearer=wearer, initial_velocity_rad_s=v0))
    return cases


@pytest.mark.parametrize("backend", BACKENDS)
def test_every_law_subject_trajectory_wearer_and_friction_matches_scalar(backend: str) -> None:
    cases = _matrix()
    res = simulate_batch(cases, duration_s=DURATION_S, record=range(len(cases)), backend=backend)
    assert res.backend == backend
    for i, c in enumerate(cases):
        assert c.trajectory is not None
        ref = simulate(
            c.plant, c.controller, c.trajectory, wearer=c.wearer, initial_velocity_rad_s=c.initial_velocity_rad_s
        )
        got = res.series[i]
        np.testing.assert_allclose(
            got["q_true_rad"], ref["q_true_rad"], atol=TOLERANCE_RAD, rtol=0, err_msg=f"case {i}"
        )
        np.testing.assert_allclose(got["tau_nm"], ref["tau_nm"], atol=1e-6, rtol=0)
        np.testing.assert_allclose(got["kp"], ref["kp"], atol=1e-6, rtol=0)
        np.testing.assert_array_equal(got["flags"], ref["flags"])
        np.testing.assert_array_equal(got["q_rad"], ref["q_rad"])
        assert res.metrics["rmse_rad"][i] == pytest.approx(ref.rmse_rad(), abs=1e-12)
        assert res.metrics["max_abs_torque_nm"][i] == pytest.approx(ref.max_abs_torque_nm(), abs=1e-9)
        hits = [res.metrics[f"{g}_limit_hits"][i] for g in ("kp", "ki", "kd")]
        assert hits == [ref.gain_limit_hits[g] for g in ("kp", "ki", "kd")]


@pytest.mark.parametrize("backend", BACKENDS)
def test_other_trajectories_encoders_and_explicit_targets_match_scalar(backend: str) -> None:
    plant = subject_preset("A").plant()
    ctrl = controller_preset("apsmc")
    trajs: list[BaseTrajectory | FadeIn] = [
        Hold(-0.9, 2.0),
        MinimumJerk(-1.2, -0.4, 1.0, 0.2, 2.0),
        FadeIn(Sine(duration_s=2.0), -1.3, 0.7),
    ]
    cases = [BatchCase(plant, ctrl, t, initial_angle_rad=-1.3) for t in trajs]
    coarse = EncoderParams(counts_per_rev=4096, velocity_cutoff_hz=40.0)
    cases.append(BatchCase(plant, ctrl, trajs[1], encoder=coarse))
    q_des = np.array([Sine(duration_s=2.0).position(k * 0.001) for k in range(2001)])
    cases.append(BatchCase(plant, ctrl, None, q_des_rad=q_des, initial_velocity_rad_s=0.6 * 2 * math.pi))
    res = simulate_batch(cases, duration_s=2.0, record=range(len(cases)), backend=backend)
    for i, c in enumerate(cases):
        traj = c.trajectory if c.trajectory is not None else Sine(duration_s=2.0)
        ref = simulate(
            c.plant, c.controller, traj, encoder=c.encoder, initial_angle_rad=c.initial_angle_rad,
            initial_velocity_rad_s=c.initial_velocity_rad_s,
        )  # fmt: skip
        np.testing.assert_allclose(res.series[i]["q_true_rad"], ref["q_true_rad"], atol=TOLERANCE_RAD, rtol=0)
        np.testing.assert_allclose(res.series[i]["qd_rad_s"], ref["qd_rad_s"], atol=1e-6, rtol=0)


class Supervised(NamedTuple):
    """Angles, trip time and reason of a scalar supervised run."""

    q_rad: npt.NDArray[np.float64]
    trip_time_s: float
    reason: str


def scalar_supervised(case: BatchCase, duration_s: float, dt_s: float = 0.001) -> Supervised:
    """The runner's tick (measure, law, wearer, supervisor, safe stop, write) on the scalar functions."""
    assert case.trajectory is not None and case.safety is not None
    n = round(duration_s / dt_s) + 1
    q0 = case.start_angle_rad()
    ps = PlantState(q0, case.initial_velocity_rad_s)
    ms = measure_init(case.encoder, q0)
    cs = initial_state(case.controller)
    ws = WearerState(0.0)
    sup = SafetySupervisor(case.safety)
    step = step_function(case.controller.kind)
    last_tau, trip_t, angles = 0.0, math.nan, []
    for k in range(n):
        t = k * dt_s
        ms, meas = measure_step(case.encoder, ms, ps.angle_rad, dt_s)
        q_des = case.trajectory.position(t)
        cs, out = step(case.controller, cs, q_des, meas.angle_rad, dt_s)
        ws, wout = wearer_step(case.wearer, ws, t, dt_s)
        tau = out.torque_nm
        if not sup.tripped:
            gains = out.kp + out.ki + out.kd
            reason = sup.check(t, meas.angle_rad, meas.velocity_rad_s, True, 0, q_des, tau, gains, 0)
            if reason is not None and sup.trip(reason, t, last_tau):
                trip_t = t
        if sup.tripped:
            tau, _ = sup.safe_stop_torque(t, meas.velocity_rad_s)
        limit = case.plant.torque_limit_nm
        last_tau = min(max(tau, -limit), limit)
        angles.append(ps.angle_rad)
        ps = plant_step(case.plant, ps, last_tau, wout.torque_nm, dt_s)
    return Supervised(np.array(angles), trip_t, sup.reason)


@pytest.mark.parametrize("backend", BACKENDS)
def test_supervisor_trips_and_safe_stop_match_the_scalar_supervisor(backend: str) -> None:
    plant = subject_preset("A").plant()
    step = SafetyStep(duration_s=4.0)
    sine = Sine(duration_s=4.0)
    cases = [
        # The 0.6 rad jump exceeds a 0.4 rad tracking limit: trips at the switch.
        BatchCase(plant, controller_preset("pid"), step, safety=SafetyLimits(tracking_error_limit_rad=0.4)),
        # PID's violent response to the jump exceeds a 2 rad/s speed limit.
        BatchCase(plant, controller_preset("apid"), step, safety=SafetyLimits(velocity_limit_rad_s=2.0)),
        # The wearer's push takes the leg past a narrow range of motion.
        BatchCase(
            plant,
            controller_preset("psmc"),
            sine,
            wearer=replace(PAPER_DISTURBANCE, max_torque_nm=40.0),
            safety=SafetyLimits(rom_min_rad=-1.5, rom_max_rad=-0.19, rom_margin_rad=0.0),
        ),
        # Within every limit: never trips.
        BatchCase(plant, controller_preset("apsmc"), sine, safety=SafetyLimits()),
    ]
    cases = [replace(c, initial_velocity_rad_s=sine.velocity(0.0)) for c in cases]
    res = simulate_batch(cases, duration_s=4.0, record=range(len(cases)), backend=backend)
    expected = ["tracking_error", "velocity", "range_of_motion", "none"]
    for i, c in enumerate(cases):
        ref = scalar_supervised(c, 4.0)
        np.testing.assert_allclose(res.series[i]["q_true_rad"], ref.q_rad, atol=TOLERANCE_RAD, rtol=0)
        assert REASON_NAMES[int(res.metrics["trip_reason"][i])] == expected[i]
        assert bool(res.metrics["tripped"][i]) == (expected[i] != "none")
        if expected[i] != "none":
            assert res.metrics["trip_time_s"][i] == pytest.approx(ref.trip_time_s, abs=1e-12)
            k_trip = round(float(res.metrics["trip_time_s"][i]) / 0.001)
            assert res.metrics["rmse_rad"][i] == pytest.approx(
                float(np.sqrt(np.mean((res.series[i]["q_des_rad"] - ref.q_rad)[: k_trip + 1] ** 2))), rel=1e-9
            )
            # After the safe stop the motor is released: zero torque to the end.
            stop_s = c.safety.safe_stop_duration_s() if c.safety else 0.0
            after = res.series[i]["t_s"] > float(res.metrics["trip_time_s"][i]) + stop_s + 0.001
            assert np.all(res.series[i]["tau_nm"][after] == 0.0)
        else:
            assert math.isnan(res.metrics["trip_time_s"][i])


def test_both_back_ends_agree_with_every_nonideality_on() -> None:
    if not numba_available():
        pytest.skip("no numba")
    everything = NonIdealities(
        actuator_delay_s=0.002, torque_bandwidth_hz=120.0, velocity_noise_rad_s=0.05, angle_noise_rad=1e-4,
        orthosis_friction_nm=0.3, orthosis_breakaway_nm=0.5, backlash_rad=0.004, can_drop_probability=0.02,
        can_latency_s=0.0002, can_jitter_s=0.0002, random_bursts_per_s=1.0, random_burst_max_mv=0.03,
    )  # fmt: skip
    cases = []
    for i, kind in enumerate(CONTROLLER_KINDS * 2):
        plant = subject_preset("AB"[i % 2]).plant(stick_slip=i >= 4)
        cases.append(
            BatchCase(plant, controller_preset(kind), SafetyStep(duration_s=3.0), nonideal=everything,
                      safety=SafetyLimits(), noise_group=i % 4, window_s=(1.0, 2.0), pair_row=0 if i else -1)
        )  # fmt: skip
    a = simulate_batch(cases, duration_s=3.0, record=range(8), seed=7, backend="numpy")
    b = simulate_batch(cases, duration_s=3.0, record=range(8), seed=7, backend="numba")
    for i in range(8):
        np.testing.assert_allclose(a.series[i]["q_true_rad"], b.series[i]["q_true_rad"], atol=TOLERANCE_RAD, rtol=0)
    for name, values in a.metrics.items():
        np.testing.assert_allclose(values, b.metrics[name], atol=1e-9, rtol=1e-9, err_msg=name)


def test_reproduction_runs_are_the_same_with_and_without_the_compiled_kernel(monkeypatch: pytest.MonkeyPatch) -> None:
    from paper import experiments

    if not numba_available():
        pytest.skip("no numba")
    specs = [s for s in experiments.plan_runs(experiments.ReproductionConfig()) if s.experiment == "disturbance"]
    batched = experiments.run_batch(specs)
    monkeypatch.setattr(experiments, "numba_available", lambda: False)
    scalar = experiments.run_batch(specs)
    for b, s in zip(batched, scalar, strict=True):
        np.testing.assert_allclose(b["q_true_rad"], s["q_true_rad"], atol=TOLERANCE_RAD, rtol=0)
        assert b.gain_limit_hits == s.gain_limit_hits


@pytest.mark.parametrize("backend", BACKENDS)
def test_five_mrad_of_angle_noise_does_not_trip_the_supervisor(backend: str) -> None:
    """The velocity check takes the angle's change over 10 ms, in the batch kernels as in the
    supervisor: 5 mrad of noise (7 rad/s on a one-tick difference) trips nothing."""
    plant = subject_preset("A").plant()
    sine = Sine(duration_s=5.0)
    noisy = NonIdealities(angle_noise_rad=0.005)
    cases = [
        BatchCase(plant, controller_preset("apsmc"), sine, nonideal=noisy, safety=SafetyLimits(), noise_group=g)
        for g in range(4)
    ]
    cases = [replace(c, initial_velocity_rad_s=sine.velocity(0.0)) for c in cases]
    res = simulate_batch(cases, duration_s=5.0, backend=backend)
    reasons = [REASON_NAMES[int(r)] for r in res.metrics["trip_reason"]]
    assert "velocity" not in reasons, reasons
