"""Closed-loop claims of the paper on the presets, and the metrics they rest on.

Every run starts on the trajectory (angle q_d(0), velocity q_d'(0)), as in the
reproduction. "Reaching" the safety test's target means entering the band
|q + 0.2| <= 0.05 rad within 3.5 s of the switch and staying there to the end of a
6 s run (:mod:`paper.metrics` explains why the band is not zero:
the fixed-gain laws settle about 0.04 rad short of the target against gravity).
"""

from __future__ import annotations

import numpy as np
import pytest

from control_core.controllers import CONTROLLER_KINDS, controller_preset
from control_core.simulate import SimulationResult, simulate
from control_core.subject import subject_preset
from control_core.trajectories import BaseTrajectory, SafetyStep, Sine
from control_core.wearer import PAPER_DISTURBANCE, RELAXED, WearerParams
from paper.metrics import (
    SAFETY_DEADLINE_S,
    SAFETY_TOLERANCE_RAD,
    gains_within_limits,
    overshoot_rad,
    predicted_static_error_rad,
    reach_time_s,
    torque_within_limit,
)

PRESETS = ("default", "paper")
SWITCH_S = 2.5
FINAL_RAD = -0.2

pytestmark = pytest.mark.slow


def _run(
    subject: str, kind: str, preset: str, traj: BaseTrajectory, wearer: WearerParams = RELAXED
) -> SimulationResult:
    return simulate(
        subject_preset(subject).plant(),
        controller_preset(kind, preset),
        traj,
        wearer=wearer,
        initial_velocity_rad_s=traj.velocity(0.0),
    )


@pytest.fixture(scope="module")
def tracking() -> dict[tuple[str, str, str], SimulationResult]:
    traj = Sine(duration_s=10.0)
    return {(p, s, k): _run(s, k, p, traj) for p in PRESETS for s in ("A", "B") for k in CONTROLLER_KINDS}


@pytest.fixture(scope="module")
def safety() -> dict[tuple[str, str], SimulationResult]:
    traj = SafetyStep(switch_time_s=SWITCH_S, final_rad=FINAL_RAD, duration_s=6.0)
    return {(p, k): _run("A", k, p, traj) for p in PRESETS for k in CONTROLLER_KINDS}


@pytest.fixture(scope="module")
def disturbance() -> dict[tuple[str, str], SimulationResult]:
    traj = Sine(duration_s=5.0)
    return {(p, k): _run("A", k, p, traj, PAPER_DISTURBANCE) for p in PRESETS for k in CONTROLLER_KINDS}


# --- tracking ---------------------------------------------------------------------------


@pytest.mark.parametrize("preset", PRESETS)
@pytest.mark.parametrize("subject", ["A", "B"])
def test_apsmc_tracks_better_than_psmc(tracking: dict, preset: str, subject: str) -> None:
    assert tracking[(preset, subject, "apsmc")].rmse_rad() < tracking[(preset, subject, "psmc")].rmse_rad()


@pytest.mark.parametrize("preset", PRESETS)
@pytest.mark.parametrize("subject", ["A", "B"])
def test_apid_tracks_better_than_pid(tracking: dict, preset: str, subject: str) -> None:
    assert tracking[(preset, subject, "apid")].rmse_rad() < tracking[(preset, subject, "pid")].rmse_rad()


@pytest.mark.parametrize("subject", ["A", "B"])
def test_default_adaptation_is_clearly_better(tracking: dict, subject: str) -> None:
    """The default preset's adaptation improves the RMSE by more than 15 %; the paper preset's barely."""
    for kind, fixed in (("apsmc", "psmc"), ("apid", "pid")):
        assert tracking[("default", subject, kind)].rmse_rad() < 0.85 * tracking[("default", subject, fixed)].rmse_rad()
        assert tracking[("paper", subject, kind)].rmse_rad() > 0.95 * tracking[("paper", subject, fixed)].rmse_rad()


@pytest.mark.parametrize("subject", ["A", "B"])
def test_psmc_tracks_like_pid(tracking: dict, subject: str) -> None:
    pid, psmc = tracking[("default", subject, "pid")].rmse_rad(), tracking[("default", subject, "psmc")].rmse_rad()
    assert abs(psmc - pid) <= 0.1 * pid


# --- safety test ------------------------------------------------------------------------


def _overshoot(res: SimulationResult) -> float:
    return overshoot_rad(res["t_s"], res["q_true_rad"], SWITCH_S, FINAL_RAD)


@pytest.mark.parametrize("preset", PRESETS)
@pytest.mark.parametrize("kind", ["psmc", "apsmc"])
def test_proxy_laws_reach_the_target_without_overshoot(safety: dict, preset: str, kind: str) -> None:
    res = safety[(preset, kind)]
    assert _overshoot(res) < 0.02
    reach = reach_time_s(res["t_s"], res["q_true_rad"], SWITCH_S, FINAL_RAD, SAFETY_TOLERANCE_RAD)
    assert reach is not None and reach <= SAFETY_DEADLINE_S


@pytest.mark.parametrize("preset", PRESETS)
def test_pid_overshoots_more_than_the_proxy_laws(safety: dict, preset: str) -> None:
    pid = _overshoot(safety[(preset, "pid")])
    assert pid > _overshoot(safety[(preset, "psmc")])
    assert pid > _overshoot(safety[(preset, "apsmc")])
    assert pid > 0.02


def test_fixed_gain_laws_settle_short_by_the_static_error(safety: dict) -> None:
    """The honest reason for the reach band: tau_static / Kp against gravity."""
    predicted = predicted_static_error_rad(subject_preset("A").plant(), controller_preset("psmc"), FINAL_RAD)
    assert 0.03 < predicted < SAFETY_TOLERANCE_RAD
    final_error = FINAL_RAD - safety[("default", "psmc")]["q_true_rad"][-1]
    np.testing.assert_allclose(final_error, predicted, rtol=0.1)


def test_proxy_recovery_is_slower_and_gentler_than_pid(safety: dict) -> None:
    t = safety[("default", "pid")]["t_s"]
    after = t >= SWITCH_S
    speed = {k: np.max(safety[("default", k)]["qd_rad_s"][after]) for k in CONTROLLER_KINDS}
    assert max(speed["psmc"], speed["apsmc"]) < min(speed["pid"], speed["apid"])


# --- invariants over every run ----------------------------------------------------------


def _all_runs(tracking: dict, safety: dict, disturbance: dict) -> list[SimulationResult]:
    return [*tracking.values(), *safety.values(), *disturbance.values()]


def test_commanded_torque_never_exceeds_its_limit(tracking: dict, safety: dict, disturbance: dict) -> None:
    for res in _all_runs(tracking, safety, disturbance):
        assert torque_within_limit(res)
        assert np.max(np.abs(res["tau_nm"])) <= 18.0


def test_gains_never_leave_their_limits(tracking: dict, safety: dict, disturbance: dict) -> None:
    for res in _all_runs(tracking, safety, disturbance):
        assert gains_within_limits(res)
        lim = res.controller.gain_limits
        if res.controller.kind in ("apid", "apsmc"):
            assert lim.kp_min <= res["kp"].min() and res["kp"].max() <= lim.kp_max
            assert lim.kd_min <= res["kd"].min() and res["kd"].max() <= lim.kd_max
        # a limit bit is set exactly on the steps counted in gain_limit_hits
        hits = sum(int(res.limit_hits(gain).sum()) for gain in ("kp", "ki", "kd"))
        assert sum(res.gain_limit_hits.values()) == hits


def test_disturbance_error_stays_small(disturbance: dict) -> None:
    res = disturbance[("default", "apsmc")]
    assert np.max(np.abs(res.true_error_rad)) < 0.2  # the paper's bound (Fig. 7)
    assert np.max(np.abs(res["tau_h_nm"])) > 5.0  # the wearer really pushes


# --- the metrics themselves -------------------------------------------------------------


def test_overshoot_definition() -> None:
    t = np.linspace(0.0, 4.0, 401)
    rising = np.interp(t, [0.0, 1.0, 1.5, 2.0, 4.0], [-0.8, -0.8, -0.15, -0.2, -0.2])  # passes -0.2 by 0.05
    np.testing.assert_allclose(overshoot_rad(t, rising, 1.0, -0.2), 0.05, rtol=1e-9)
    short = np.where(t < 1.0, -0.8, -0.24)
    assert overshoot_rad(t, short, 1.0, -0.2) == 0.0
    falling = np.interp(t, [0.0, 1.0, 1.5, 4.0], [0.0, 0.0, -0.25, -0.25])  # travels down, passes -0.2 by 0.05
    np.testing.assert_allclose(overshoot_rad(t, falling, 1.0, -0.2), 0.05, rtol=1e-12)
    assert overshoot_rad(t, falling, 10.0, -0.2) == 0.0


def test_reach_time_definition() -> None:
    t = np.linspace(0.0, 4.0, 401)
    q = np.where(t < 2.0, -0.8, -0.22)
    np.testing.assert_allclose(reach_time_s(t, q, 1.0, -0.2, 0.05), 1.0, atol=1e-9)
    q_leaves = q.copy()
    q_leaves[-1] = -0.5
    assert reach_time_s(t, q_leaves, 1.0, -0.2, 0.05) is None
    assert reach_time_s(t, np.full_like(t, -0.2), 1.0, -0.2, 0.05) == 0.0
