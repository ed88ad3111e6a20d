"""Each non-ideality of the batch simulator against a case that can be checked by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from control_core.batch import REASON_NAMES, BatchCase, NonIdealities, simulate_batch
from control_core.contract import SampleFlag
from control_core.controllers import ControllerParams, controller_preset
from control_core.plant import EncoderParams, PlantParams
from control_core.safety import SafetyLimits
from control_core.subject import subject_preset
from control_core.trajectories import Hold, Sine
from control_core.validation import ParameterError
from control_core.wearer import WearerParams

DT = 0.001
SINE = Sine(duration_s=3.0)


def _run(nonideal: NonIdealities, *, seed: int = 0, **kw: object) -> dict[str, np.ndarray]:
    case = BatchCase(
        subject_preset("A").plant(), controller_preset("apsmc"), SINE, initial_velocity_rad_s=SINE.velocity(0.0),
        nonideal=nonideal, **kw,  # type: ignore[arg-type]
    )  # fmt: skip
    return simulate_batch([case], duration_s=3.0, record=[0], seed=seed).series[0]


def test_actuator_delay_applies_each_torque_k_steps_late() -> None:
    s = _run(NonIdealities(actuator_delay_s=0.002))
    np.testing.assert_array_equal(s["tau_applied_nm"][:2], 0.0)
    np.testing.assert_array_equal(s["tau_applied_nm"][2:], s["tau_nm"][:-2])


def test_torque_loop_is_first_order_with_its_bandwidth() -> None:
    bandwidth_hz = 80.0
    s = _run(NonIdealities(torque_bandwidth_hz=bandwidth_hz))
    cmd, out = s["tau_nm"], s["tau_applied_nm"]
    decay = math.exp(-2.0 * math.pi * bandwidth_hz * DT)  # exact response over one period
    np.testing.assert_allclose(out[1:], cmd[1:] + (out[:-1] - cmd[1:]) * decay, atol=1e-9)
    assert np.max(np.abs(out - cmd)) > 0.1  # the lag is visible


def test_encoder_resolution_quantises_the_angle() -> None:
    counts = 1024
    res = 2.0 * math.pi / counts
    s = _run(NonIdealities(), encoder=EncoderParams(counts_per_rev=counts))
    steps = s["q_rad"] / res
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-9)
    assert np.max(np.abs(s["q_rad"] - s["q_true_rad"])) <= res / 2 + 1e-12


def test_velocity_noise_is_seeded_and_has_its_standard_deviation() -> None:
    clean = _run(NonIdealities())
    noisy = _run(NonIdealities(velocity_noise_rad_s=0.2), seed=3)
    again = _run(NonIdealities(velocity_noise_rad_s=0.2), seed=3)
    other = _run(NonIdealities(velocity_noise_rad_s=0.2), seed=4)
    # The laws differentiate the angle themselves: the motion is unchanged.
    np.testing.assert_array_equal(noisy["q_true_rad"], clean["q_true_rad"])
    residual = noisy["qd_rad_s"] - clean["qd_rad_s"]
    assert np.std(residual) == pytest.approx(0.2, rel=0.08)
    np.testing.assert_array_equal(noisy["qd_rad_s"], again["qd_rad_s"])
    assert not np.array_equal(noisy["qd_rad_s"], other["qd_rad_s"])


def _pushed_free_joint(nonideal: NonIdealities) -> dict[str, np.ndarray]:
    """A joint with no gravity, stiffness or plant friction, no control, pushed by ~1 N m."""
    plant = PlantParams(inertia_kgm2=0.4, gravity_torque_nm=0.0, coulomb_nm=0.0, viscous_nm_s_rad=0.0,
                        stiffness_nm_rad=0.0, rest_angle_rad=-1.0)  # fmt: skip
    wearer = WearerParams(baseline_mv=0.01, emg_max_mv=0.05, max_torque_nm=5.0)  # 0.2 activation: 1 N m
    ctrl = ControllerParams(kind="pid", kp=0.0, ki=0.0, kd=0.0)
    case = BatchCase(plant, ctrl, Hold(-1.0, 1.0), wearer=wearer, nonideal=nonideal,
                     encoder=EncoderParams(counts_per_rev=0))  # fmt: skip
    return simulate_batch([case], duration_s=1.0, record=[0]).series[0]


def test_orthosis_stick_slip_holds_below_breakaway_and_slides_above() -> None:
    held = _pushed_free_joint(NonIdealities(orthosis_friction_nm=1.2, orthosis_breakaway_nm=1.5))
    assert np.max(held["tau_h_nm"]) == pytest.approx(1.0, abs=1e-3)
    np.testing.assert_array_equal(held["q_true_rad"], -1.0)
    sliding = _pushed_free_joint(NonIdealities(orthosis_friction_nm=0.5, orthosis_breakaway_nm=0.6))
    moving = sliding["tau_h_nm"] > 0.6
    first = int(np.argmax(moving))
    assert np.all(sliding["q_true_rad"][: first + 1] == -1.0)
    # Past breakaway the net torque is the push minus the kinetic level: v = sum (tau_h - 0.5) dt / J.
    expected_v = float(np.sum(sliding["tau_h_nm"][first:-1] - 0.5) * DT / 0.4)
    measured_v = (sliding["q_true_rad"][-1] - sliding["q_true_rad"][-2]) / DT
    assert measured_v == pytest.approx(expected_v, rel=0.02)


def test_backlash_is_a_play_operator_between_joint_and_encoder() -> None:
    width = 0.008
    s = _run(NonIdealities(backlash_rad=width), encoder=EncoderParams(counts_per_rev=0))
    q, seen = s["q_true_rad"], s["q_rad"]
    play = q[0]
    for k in range(q.shape[0]):
        play = min(max(play, q[k] - width / 2), q[k] + width / 2)
        assert seen[k] == pytest.approx(play, abs=1e-15)
    assert np.max(np.abs(seen - q)) == pytest.approx(width / 2, rel=1e-6)
    clean = _run(NonIdealities(), encoder=EncoderParams(counts_per_rev=0))
    assert not np.allclose(q, clean["q_true_rad"], atol=1e-4)  # the law acts on what it sees


def test_lost_can_replies_hold_the_previous_measurement() -> None:
    s = _run(NonIdealities(can_drop_probability=0.3))
    stale = (s["flags"].astype(int) & int(SampleFlag.STALE_FEEDBACK)) != 0
    assert stale.mean() == pytest.approx(0.3, abs=0.03)
    k = np.flatnonzero(stale)
    np.testing.assert_array_equal(s["q_rad"][k], s["q_rad"][k - 1])
    assert np.any(s["q_rad"][1:][~stale[1:]] != s["q_rad"][:-1][~stale[1:]])


def test_late_replies_follow_the_latency_distribution() -> None:
    # Latency 0.2 ms + Exp(0.3 ms): later than 0.8 ms with probability exp(-2).
    s = _run(NonIdealities(can_latency_s=0.0002, can_jitter_s=0.0003, can_reply_timeout_s=0.0008))
    assert ((s["flags"].astype(int) & int(SampleFlag.STALE_FEEDBACK)) != 0).mean() == pytest.approx(
        math.exp(-2.0), abs=0.025
    )


def test_a_long_can_outage_trips_the_supervisor_for_stale_feedback() -> None:
    outage = NonIdealities(can_drop_probability=0.85)
    plant = subject_preset("A").plant()
    case = BatchCase(plant, controller_preset("psmc"), SINE, nonideal=outage, safety=SafetyLimits())
    res = simulate_batch([case], duration_s=3.0)
    assert bool(res.metrics["tripped"][0])
    assert REASON_NAMES[int(res.metrics["trip_reason"][0])] == "stale_feedback"


def test_random_bursts_push_both_ways_seeded_and_bounded() -> None:
    bursts = NonIdealities(random_bursts_per_s=2.0, random_burst_max_mv=0.04)
    plant = subject_preset("B").plant()
    cases = [BatchCase(plant, controller_preset("psmc"), SINE, nonideal=bursts) for _ in range(12)]
    a = simulate_batch(cases, duration_s=3.0, record=range(12), seed=11)
    b = simulate_batch(cases, duration_s=3.0, record=range(12), seed=11)
    tau_h = np.stack([a.series[i]["tau_h_nm"] for i in range(12)])
    np.testing.assert_array_equal(tau_h, np.stack([b.series[i]["tau_h_nm"] for i in range(12)]))
    assert tau_h.max() > 0.5 and tau_h.min() < -0.5
    assert np.max(np.abs(tau_h)) <= 10.0  # activation of either muscle stays within [0, 1]
    assert len({round(float(np.abs(t).sum()), 6) for t in tau_h}) == 12  # each case its own draw


def test_cases_of_one_noise_group_share_their_draws() -> None:
    noisy = NonIdealities(velocity_noise_rad_s=0.1, can_drop_probability=0.1)
    plant = subject_preset("A").plant()
    cases = [BatchCase(plant, controller_preset(k), SINE, nonideal=noisy, noise_group=5) for k in ("pid", "apsmc")]
    res = simulate_batch(cases, duration_s=1.0, record=[0, 1])
    stale = [(res.series[i]["flags"].astype(int) & int(SampleFlag.STALE_FEEDBACK)) != 0 for i in (0, 1)]
    np.testing.assert_array_equal(stale[0], stale[1])


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"actuator_delay_s": 0.02}, "actuator_delay_s"),
        ({"torque_bandwidth_hz": -1.0}, "torque_bandwidth_hz"),
        ({"backlash_rad": -0.001}, "backlash_rad"),
        ({"can_drop_probability": 1.0}, "can_drop_probability"),
        ({"orthosis_friction_nm": 0.5, "orthosis_breakaway_nm": 0.2}, "orthosis_breakaway_nm"),
    ],
)
def test_impossible_nonidealities_are_refused_naming_the_field(changes: dict[str, float], field: str) -> None:
    with pytest.raises(ParameterError) as err:
        NonIdealities(**changes)
    assert err.value.field == field
