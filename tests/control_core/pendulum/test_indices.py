"""Clinical indices of a free swing: hand-checkable traces and the two reflex presets."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from control_core.pendulum import (
    PendulumIndexError,
    PendulumPhase,
    PendulumProtocol,
    PendulumSimConfig,
    pendulum_indices,
    simulate_pendulum,
)
from control_core.pendulum.indices import R2_UNIMPAIRED, turning_points
from control_core.reflex import RELAXED_REFLEX, SPASTIC_REFLEX, ReflexParams
from control_core.subject import subject_preset

DT = 0.001
Q_REST, A0, SIGMA, OMEGA = -1.55, 1.4, 0.9, 5.5


def damped_cosine(duration_s: float = 20.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """q = q_rest + A0 exp(-sigma t) cos(omega t), its exact velocity, sampled at 1 kHz."""
    t = np.arange(0.0, duration_s, DT)
    env = A0 * np.exp(-SIGMA * t)
    q = Q_REST + env * np.cos(OMEGA * t)
    v = -env * (SIGMA * np.cos(OMEGA * t) + OMEGA * np.sin(OMEGA * t))
    return t, q, v


def test_damped_cosine_gives_the_r2_computed_by_hand() -> None:
    t, q, v = damped_cosine()
    ix = pendulum_indices(t, q, v)
    # Extrema where tan(omega t) = -sigma / omega: t_k = (k pi - atan(sigma / omega)) / omega;
    # |q(t_k) - q_rest| = A0 exp(-sigma t_k) omega / sqrt(sigma^2 + omega^2).
    phi = math.atan(SIGMA / OMEGA)
    t1 = (math.pi - phi) / OMEGA
    overshoot = A0 * math.exp(-SIGMA * t1) * OMEGA / math.hypot(SIGMA, OMEGA)
    assert ix.start_angle_rad == pytest.approx(Q_REST + A0)
    assert ix.plateau_angle_rad == pytest.approx(Q_REST, abs=1e-6)
    assert ix.a0_rad == pytest.approx(A0, abs=1e-6)
    # Sampling at 1 kHz misses the analytic minimum by at most |q''| (dt / 2)^2 / 2, about 3e-6 rad.
    assert ix.first_min_angle_rad == pytest.approx(Q_REST - overshoot, abs=5e-6)
    assert ix.r2 == pytest.approx(1.0 + overshoot / A0, abs=1e-5)
    assert ix.r2_normalised == pytest.approx(ix.r2 / R2_UNIMPAIRED)
    assert ix.first_period_s == pytest.approx(2 * math.pi / OMEGA, abs=2e-3)
    assert ix.peak_flexion_speed_rad_s == pytest.approx(float(-np.min(v)))


def test_oscillations_count_reversals_whose_swing_exceeds_the_threshold() -> None:
    t, q, v = damped_cosine()
    threshold = 0.035
    phi = math.atan(SIGMA / OMEGA)
    amplitude = [
        A0 * math.exp(-SIGMA * (k * math.pi - phi) / OMEGA) * OMEGA / math.hypot(SIGMA, OMEGA) for k in range(1, 60)
    ]
    # Turning point k counts when the swing after it (|x_k| + |x_(k+1)|) reaches the threshold.
    expected = sum(1 for a, b in itertools.pairwise(amplitude) if a + b >= threshold)
    ix = pendulum_indices(t, q, v, reversal_threshold_rad=threshold)
    assert ix.oscillation_count == expected
    assert len(turning_points(q, threshold)) == expected
    assert pendulum_indices(t, q, v, reversal_threshold_rad=0.2).oscillation_count < expected


def test_duration_is_the_last_exit_from_the_settle_band() -> None:
    t, q, v = damped_cosine()
    band = 0.0175
    ix = pendulum_indices(t, q, v, settle_band_rad=band)
    last = t[np.flatnonzero(np.abs(q - Q_REST) > band)[-1]]
    assert ix.duration_s == pytest.approx(last, abs=2 * DT)
    # The envelope crosses the band at ln(A0 / band) / sigma; the last exit is before it.
    assert ix.duration_s <= math.log(A0 / band) / SIGMA


def test_a_catch_that_stops_the_leg_above_rest_gives_r2_below_one() -> None:
    t = np.arange(0.0, 6.0, DT)
    start, catch = -0.15, -1.2
    q = np.where(t < 0.5, start + (catch - start) * np.sin(0.5 * math.pi * t / 0.5) ** 2, catch)
    slide = t >= 1.0  # after a 0.5 s stop the leg creeps down to rest
    q = np.where(slide, Q_REST + (catch - Q_REST) * np.exp(-(t - 1.0) / 0.3), q)
    v = np.gradient(q, DT)
    ix = pendulum_indices(t, q, v)
    assert ix.first_min_angle_rad == pytest.approx(catch, abs=1e-6)
    assert ix.r2 == pytest.approx((start - catch) / (start - Q_REST), abs=1e-3)
    assert ix.r2 < 1.0
    assert ix.oscillation_count == 0
    assert ix.first_period_s is None


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda t, q, v: (t, q + 0.3 * np.sin(3 * t), v), "has not settled"),
        (lambda t, q, v: (t, np.full_like(q, Q_REST), np.zeros_like(v)), "flat trace"),
        (lambda t, q, v: (t, np.where(t > 3, np.nan, q), v), "non-finite"),
        (lambda t, q, v: (t[:-1], q, v), "one length"),
        (lambda t, q, v: (t[:5], q[:5], v[:5]), "at least 10"),
        (lambda t, q, v: (t[:600], q[:600], v[:600]), "lasts 0.60 s"),
        (lambda t, q, v: (t[::-1], q, v), "not strictly increasing"),
    ],
)
def test_bad_traces_say_why(mutate, message: str) -> None:  # type: ignore[no-untyped-def]
    t, q, v = mutate(*damped_cosine())
    with pytest.raises(PendulumIndexError, match=message) as info:
        pendulum_indices(t, q, v)
    assert str(info.value).startswith("cannot compute pendulum indices: ")


def _release_r2(subject: str, reflex: ReflexParams) -> list[float]:
    rec = simulate_pendulum(
        PendulumProtocol(trials=2), PendulumSimConfig(plant=subject_preset(subject).plant(), reflex=reflex)
    )
    c = rec.columns
    out = []
    for k in range(2):
        m = (rec.trial == k) & (rec.phase == PendulumPhase.RELEASE)
        out.append(pendulum_indices(c["t_s"][m], c["q_rad"][m], c["qd_rad_s"][m]).r2)
    return out


@pytest.mark.parametrize("subject", ["A", "B"])
def test_spastic_reflex_lowers_r2_well_below_the_unimpaired_value(subject: str) -> None:
    relaxed, spastic = _release_r2(subject, RELAXED_REFLEX), _release_r2(subject, SPASTIC_REFLEX)
    assert min(relaxed) > 1.25  # the assumed B and K of A and B already damp it below 1.6
    assert max(spastic) < 1.1
    assert min(relaxed) - max(spastic) > 0.2
