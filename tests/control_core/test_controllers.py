"""The four control laws against hand-computed steps, equivalences and invariants.

The expected values are written out from the equations of
``shared/design/control-notes.md`` with the numbers of each step, independently of the
implementation.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from control_core.controllers import (
    CONTROLLER_KINDS,
    UNLIMITED,
    AdaptationRates,
    Controller,
    ControllerParams,
    ControllerState,
    GainLimits,
    bounded_update,
    controller_preset,
    initial_state,
    pid_step,
    psmc_step,
)
from control_core.controllers.gains import KD_LIMIT_BIT, KI_LIMIT_BIT, KP_LIMIT_BIT
from control_core.plant import EncoderParams
from control_core.simulate import simulate
from control_core.subject import subject_preset
from control_core.trajectories import Sine
from control_core.validation import ParameterError

T = 0.001
RTOL = 1e-12


def _params(kind: str, **kw: object) -> ControllerParams:
    base = {"kp": 300.0, "ki": 2.0, "kd": 7.0, "h_s": 0.5, "force_limit_nm": 18.0, "torque_limit_nm": 18.0}
    base.update(kw)
    return ControllerParams(kind=kind, **base)  # type: ignore[arg-type]


# --- PID --------------------------------------------------------------------------------


def test_pid_three_hand_computed_steps() -> None:
    p = _params("pid")
    s = initial_state(p)
    # Step 1: e = 0.01, no derivative kick (e_prev := e), I = 0.001 * 0.01 = 1e-5.
    s, out = pid_step(p, s, 0.01, 0.0, T)
    np.testing.assert_allclose(out.torque_nm, 300 * 0.01 + 2 * 1e-5 + 7 * 0.0, rtol=RTOL)  # 3.00002
    # Step 2: e = 0.012, I = 1e-5 + 1.2e-5 = 2.2e-5, e' = (0.012 - 0.01) / 0.001 = 2.
    s, out = pid_step(p, s, 0.012, 0.0, T)
    np.testing.assert_allclose(out.torque_nm, 300 * 0.012 + 2 * 2.2e-5 + 7 * 2.0, rtol=RTOL)  # 17.600044
    # Step 3: e = 0.5 - 0.489 = 0.011, I = 3.3e-5, e' = -1.
    s, out = pid_step(p, s, 0.5, 0.489, T)
    np.testing.assert_allclose(out.torque_nm, 300 * 0.011 + 2 * 3.3e-5 + 7 * -1.0, rtol=1e-9)  # -3.699934
    np.testing.assert_allclose(s.a1, 3.3e-5, rtol=1e-9)
    assert (out.kp, out.ki, out.kd) == (300.0, 2.0, 7.0)
    assert out.proxy_rad == 0.5 and not out.saturated and out.limit_bits == 0


def test_pid_clamps_at_torque_limit() -> None:
    p = _params("pid")
    _, out = pid_step(p, initial_state(p), 1.0, 0.0, T)  # 300 N m asked
    assert out.torque_nm == 18.0 and out.saturated
    _, out = pid_step(p, initial_state(p), -1.0, 0.0, T)
    assert out.torque_nm == -18.0 and out.saturated


def test_apid_adaptation_two_hand_computed_steps() -> None:
    p = _params("apid", adaptation=AdaptationRates(kp=1e5, ki=1e3, kd=10.0), gain_limits=UNLIMITED)
    s = initial_state(p)
    # Step 1: e = 0.01, I = 1e-5, e' = 0; output with the initial gains.
    s, out = pid_step(p, s, 0.01, 0.0, T)
    np.testing.assert_allclose(out.torque_nm, 3.00002, rtol=RTOL)
    kp1 = 300 + T * 1e5 * 0.01 * 0.01  # 300.01
    ki1 = 2 + T * 1e3 * 0.01 * 1e-5  # 2.0000001
    kd1 = 7 + T * 10 * 0.01 * 0.0  # 7
    np.testing.assert_allclose([out.kp, out.ki, out.kd], [kp1, ki1, kd1], rtol=RTOL)
    # Step 2: e = 0.012, I = 2.2e-5, e' = 2; output uses the adapted gains of step 1.
    s, out = pid_step(p, s, 0.012, 0.0, T)
    np.testing.assert_allclose(out.torque_nm, kp1 * 0.012 + ki1 * 2.2e-5 + kd1 * 2.0, rtol=RTOL)
    kp2 = kp1 + T * 1e5 * 0.012 * 0.012
    ki2 = ki1 + T * 1e3 * 0.012 * 2.2e-5
    kd2 = kd1 + T * 10 * 0.012 * 2.0
    np.testing.assert_allclose([out.kp, out.ki, out.kd], [kp2, ki2, kd2], rtol=RTOL)
    assert out.limit_bits == 0


# --- PSMC -------------------------------------------------------------------------------

C0 = (7 + 300 * 0.001 + 2 * 0.001**2) / 0.001**2  # 7.300002e6
C1 = (2 * 7 + 300 * 0.001) / 0.001**2  # 1.43e7
C2 = 7 / 0.001**2  # 7e6


def test_psmc_three_hand_computed_steps() -> None:
    p = _params("psmc")
    s = initial_state(p)
    # Step 1: e = 0.01, e_prev := e, a_{-1} = a_{-2} = 0 -> sigma = 0.01.
    a_1 = (0.001**2 * 0.01 + (0.001 + 2 * 0.5) * 0 - 0.5 * 0) / (0.001 + 0.5)  # 1.996008e-8
    f_1 = C0 * a_1 - C1 * 0 + C2 * 0  # 0.14571 N m, inside F: proxy on the surface
    s, out = psmc_step(p, s, 0.01, 0.0, T)
    np.testing.assert_allclose(out.torque_nm, f_1, rtol=RTOL)
    np.testing.assert_allclose(out.proxy_rad, 0.0 + (a_1 - 0) / 0.001, rtol=RTOL)
    assert not out.saturated
    # Step 2: e = 0.012, sigma = 0.012 + 0.5 * (0.012 - 0.01) / 0.001 = 1.012.
    a_2 = (0.001**2 * 1.012 + 1.001 * a_1 - 0.5 * 0) / 0.501
    f_2 = C0 * a_2 - C1 * a_1 + C2 * 0  # about 14.75 N m, still inside F
    s, out = psmc_step(p, s, 0.012, 0.0, T)
    np.testing.assert_allclose(out.torque_nm, f_2, rtol=1e-9)
    assert abs(f_2) < 18 and not out.saturated
    # Step 3: e = 0.03, sigma = 0.03 + 0.5 * 0.018 / 0.001 = 9.03: f* > F, the proxy leaves
    # the surface, f = F and a solves F = c0 a - c1 a_2 + c2 a_1.
    a_star = (0.001**2 * 9.03 + 1.001 * a_2 - 0.5 * a_1) / 0.501
    assert C0 * a_star - C1 * a_2 + C2 * a_1 > 18
    a_3 = (18 + C1 * a_2 - C2 * a_1) / C0
    s, out = psmc_step(p, s, 0.03, 0.0, T)
    assert out.torque_nm == 18.0 and out.saturated
    np.testing.assert_allclose(s.a1, a_3, rtol=1e-9)
    np.testing.assert_allclose(s.a2, a_2, rtol=RTOL)
    np.testing.assert_allclose(out.proxy_rad, (a_3 - a_2) / 0.001, rtol=1e-9)


def test_apsmc_adaptation_hand_computed() -> None:
    lam = AdaptationRates(kp=1e5, ki=1e3, kd=10.0)
    p = _params("apsmc", adaptation=lam, gain_limits=UNLIMITED)
    s = initial_state(p)
    s, out = psmc_step(p, s, 0.01, 0.0, T)
    a_1 = 1e-8 / 0.501
    da = (a_1 - 0) / 0.001
    dda = (a_1 - 2 * 0 + 0) / 0.001**2
    kp1, ki1, kd1 = 300 + T * 1e5 * da * da, 2 + T * 1e3 * da * a_1, 7 + T * 10 * da * dda
    np.testing.assert_allclose([out.kp, out.ki, out.kd], [kp1, ki1, kd1], rtol=RTOL)
    # Step 2 uses the adapted gains in c0, c1, c2.
    c0 = (kd1 + kp1 * T + ki1 * T**2) / T**2
    c1 = (2 * kd1 + kp1 * T) / T**2
    a_2 = (T**2 * 1.012 + 1.001 * a_1) / 0.501
    s, out = psmc_step(p, s, 0.012, 0.0, T)
    np.testing.assert_allclose(out.torque_nm, c0 * a_2 - c1 * a_1, rtol=1e-9)
    da2 = (a_2 - a_1) / T
    np.testing.assert_allclose(out.kp, kp1 + T * 1e5 * da2 * da2, rtol=RTOL)


def test_psmc_force_bound_is_min_of_f_and_torque_limit() -> None:
    p = _params("psmc", force_limit_nm=50.0, torque_limit_nm=10.0)
    _, out = psmc_step(p, initial_state(p), 1.0, 0.0, T)
    _, out2 = psmc_step(p, ControllerState(0.0, 0.0, 0.0, 300, 2, 7, True), 1.0, 0.0, T)
    assert abs(out.torque_nm) <= 10.0 and out2.torque_nm == 10.0


def test_psmc_with_huge_force_limit_equals_pid_open_loop() -> None:
    """Same error sequence starting from zero error: PSMC with F -> inf is PID."""
    big = 1e12
    pid = _params("pid", torque_limit_nm=big)
    psmc = _params("psmc", force_limit_nm=big, torque_limit_nm=big)
    rng = np.random.default_rng(1)
    errors = np.concatenate([[0.0], np.cumsum(rng.normal(0, 0.002, 300))])
    s_pid, s_psmc = initial_state(pid), initial_state(psmc)
    for e in errors:
        s_pid, o_pid = pid_step(pid, s_pid, -0.5 + e, -0.5, T)
        s_psmc, o_psmc = psmc_step(psmc, s_psmc, -0.5 + e, -0.5, T)
        np.testing.assert_allclose(o_psmc.torque_nm, o_pid.torque_nm, rtol=1e-7, atol=1e-7)
        np.testing.assert_allclose(o_psmc.proxy_rad, -0.5 + e, atol=1e-9)  # proxy = q + e = q_d


def test_psmc_with_huge_force_limit_equals_pid_closed_loop() -> None:
    """Closed loop on subject A from zero error (exact encoder): the same run step by step."""
    big = 1e9
    plant = subject_preset("A").plant()
    traj = Sine(duration_s=2.0)
    runs = {
        kind: simulate(
            plant,
            replace(controller_preset(kind, "paper"), force_limit_nm=big, torque_limit_nm=big),
            traj,
            encoder=EncoderParams(counts_per_rev=0),
            initial_velocity_rad_s=traj.velocity(0.0),
        )
        for kind in ("pid", "psmc")
    }
    np.testing.assert_allclose(runs["psmc"]["tau_nm"], runs["pid"]["tau_nm"], rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(runs["psmc"]["q_true_rad"], runs["pid"]["q_true_rad"], atol=1e-9)


# --- gain limits ------------------------------------------------------------------------


def test_bounded_update_rate_min_max() -> None:
    assert bounded_update(10.0, 5.0, 0.1, 0.0, 100.0, 10.0) == (10.5, False)
    assert bounded_update(10.0, 500.0, 0.1, 0.0, 100.0, 10.0) == (11.0, True)  # rate limit
    assert bounded_update(10.0, -500.0, 0.1, 0.0, 100.0, 10.0) == (9.0, True)
    assert bounded_update(99.9, 5.0, 0.1, 0.0, 100.0, 10.0) == (100.0, True)  # max
    assert bounded_update(0.1, -5.0, 0.1, 0.0, 100.0, 10.0) == (0.0, True)  # min


def test_adaptive_limits_hold_and_are_reported() -> None:
    limits = GainLimits(kp_min=0, kp_max=300.0, ki_min=0, ki_max=2.0, kd_min=0, kd_max=7.0)
    p = _params("apid", adaptation=AdaptationRates(1e6, 1e6, 1e6), gain_limits=limits)
    s = initial_state(p)
    s, out = pid_step(p, s, 0.1, 0.0, T)  # every gain would rise: all at their max
    assert (out.kp, out.ki, out.kd) == (300.0, 2.0, 7.0)
    assert out.limit_bits & KP_LIMIT_BIT and out.limit_bits & KI_LIMIT_BIT
    assert not out.limit_bits & KD_LIMIT_BIT  # e' = 0 on the first step: Kd does not move


def test_initial_gains_outside_limits_refused() -> None:
    with pytest.raises(ParameterError) as err:
        _params("apsmc", kp=2000.0, gain_limits=GainLimits(kp_max=1000.0))
    assert err.value.field == "kp"


def test_unknown_kind_and_preset_refused() -> None:
    with pytest.raises(ParameterError, match="unknown controller"):
        controller_preset("lqr")
    with pytest.raises(ParameterError, match="unknown preset"):
        controller_preset("pid", "fast")


def test_controller_object_matches_step_function() -> None:
    p = controller_preset("apsmc")
    ctrl = Controller(p)
    s = initial_state(p)
    for q_des, q in ((-0.8, -0.8), (-0.79, -0.801), (-0.78, -0.79)):
        s, expected = psmc_step(p, s, q_des, q, T)
        assert ctrl.step(q_des, q, T) == expected
    ctrl.set_gain_limits(replace(p.gain_limits, kp_max=200.0, kp_min=100.0))
    assert ctrl.state.kp == 200.0 and ctrl.params.kp == 200.0


# --- properties -------------------------------------------------------------------------


@st.composite
def law_case(draw: st.DrawFn) -> tuple[ControllerParams, ControllerState, list[tuple[float, float]], float]:
    kind = draw(st.sampled_from(CONTROLLER_KINDS))
    kp = draw(st.floats(0.0, 2000.0))
    ki = draw(st.floats(0.0, 500.0))
    kd = draw(st.floats(0.0, 50.0))
    assume(kind in ("pid", "apid") or kp + ki + kd > 0)  # refused by ControllerParams otherwise
    limits = GainLimits(
        kp_min=draw(st.floats(0.0, kp)),
        kp_max=kp + draw(st.floats(0.0, 3000.0)),
        ki_min=draw(st.floats(0.0, ki)),
        ki_max=ki + draw(st.floats(0.0, 500.0)),
        kd_min=draw(st.floats(0.0, kd)),
        kd_max=kd + draw(st.floats(0.0, 50.0)),
        kp_rate_max_per_s=draw(st.floats(1e-3, 1e5)),
        ki_rate_max_per_s=draw(st.floats(1e-3, 1e5)),
        kd_rate_max_per_s=draw(st.floats(1e-3, 1e5)),
    )
    params = ControllerParams(
        kind=kind,
        kp=kp,
        ki=ki,
        kd=kd,
        h_s=draw(st.floats(0.01, 5.0)),
        force_limit_nm=draw(st.floats(0.1, 100.0)),
        torque_limit_nm=draw(st.floats(0.1, 100.0)),
        adaptation=AdaptationRates(*(draw(st.floats(0.0, 1e5)) for _ in range(3))),
        gain_limits=limits,
    )
    state = ControllerState(
        a1=draw(st.floats(-10.0, 10.0)),
        a2=draw(st.floats(-10.0, 10.0)),
        e_prev=draw(st.floats(-3.0, 3.0)),
        kp=draw(st.floats(limits.kp_min, limits.kp_max)),
        ki=draw(st.floats(limits.ki_min, limits.ki_max)),
        kd=draw(st.floats(limits.kd_min, limits.kd_max)),
        started=draw(st.booleans()),
    )
    if kind in ("pid", "psmc"):
        state = state._replace(kp=kp, ki=ki, kd=kd)  # fixed-gain laws carry their parameters' gains
    inputs = draw(st.lists(st.tuples(st.floats(-3.0, 3.0), st.floats(-3.0, 3.0)), min_size=1, max_size=8))
    dt = draw(st.floats(1e-4, 1e-2))
    return params, state, inputs, dt


def _expected_bits(p: ControllerParams, s: ControllerState, new: ControllerState, e: float, dt: float) -> int:
    """Which gains a limit must have held, recomputed from the notes' adaptation rules."""
    if p.kind == "apid":
        e_prev = s.e_prev if s.started else e
        signals = (e * e, e * new.a1, e * (e - e_prev) / dt)
    else:
        a1, a2 = (s.a1, s.a2) if s.started else (0.0, 0.0)
        da = (new.a1 - a1) / dt
        signals = (da * da, da * new.a1, da * (new.a1 - 2 * a1 + a2) / dt**2)
    bits = 0
    lim = p.gain_limits
    for bit, name, gain, x in zip(
        (KP_LIMIT_BIT, KI_LIMIT_BIT, KD_LIMIT_BIT), ("kp", "ki", "kd"), (s.kp, s.ki, s.kd), signals, strict=True
    ):
        step = getattr(p.adaptation, name) * x * dt
        max_step = getattr(lim, f"{name}_rate_max_per_s") * dt
        held = step > max_step or step < -max_step
        raw = gain + min(max(step, -max_step), max_step)
        held = held or raw > getattr(lim, f"{name}_max") or raw < getattr(lim, f"{name}_min")
        bits |= bit if held else 0
    return bits


@settings(max_examples=300, deadline=None)
@given(law_case())
def test_law_invariants(case: tuple[ControllerParams, ControllerState, list[tuple[float, float]], float]) -> None:
    params, state, inputs, dt = case
    lim = params.gain_limits
    bound = params.torque_limit_nm
    if params.kind in ("psmc", "apsmc"):
        bound = min(bound, params.force_limit_nm)
    step = pid_step if params.kind in ("pid", "apid") else psmc_step
    for q_des, q in inputs:
        new, out = step(params, state, q_des, q, dt)
        assert abs(out.torque_nm) <= bound
        values = (out.torque_nm, out.proxy_rad, out.kp, out.ki, out.kd, new.a1, new.a2, new.e_prev)
        assert all(math.isfinite(v) for v in values)
        assert (out.kp, out.ki, out.kd) == (new.kp, new.ki, new.kd)
        if params.kind in ("apid", "apsmc"):
            assert lim.kp_min <= out.kp <= lim.kp_max
            assert lim.ki_min <= out.ki <= lim.ki_max
            assert lim.kd_min <= out.kd <= lim.kd_max
            assert out.limit_bits == _expected_bits(params, state, new, q_des - q, dt)
        else:
            assert (out.kp, out.ki, out.kd) == (state.kp, state.ki, state.kd)
            assert out.limit_bits == 0
        state = new
