"""How sure an identification is: standard errors that allow for correlated errors, and flags.

The errors of a simulation fit are correlated over a whole swing; the textbook standard
errors take each sample for an independent one. Measured on random legs before this
change, their 95 % intervals held the truth in almost none of the values.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.signal import lfilter

from control_core.identification.intervals import uncertainty_flags
from control_core.identification.refine import block_std_errors
from sessions.reports.pendulum import analyse
from testbed.sensor_conditions import CONDITIONS, random_legs, recorded_test


def _coverage(draws: int, correlation: float) -> tuple[float, float]:
    """Share of 95 % intervals holding the truth: block standard errors, textbook ones."""
    rng = np.random.default_rng(3)
    n = 6000
    t = np.linspace(0.0, 1.0, n)
    x = np.column_stack([np.ones(n), np.sin(7.0 * t), t])
    truth = np.array([1.0, 0.5, -0.2])
    block = textbook = 0
    for _ in range(draws):
        errors = lfilter([1.0], [1.0, -correlation], rng.normal(0.0, 1e-3, n))
        y = x @ truth + errors
        beta, *_ = np.linalg.lstsq(x, y, rcond=None)
        residuals = x @ beta - y
        se_block = block_std_errors(x, residuals, 500)
        se_text = np.sqrt(np.diag(np.linalg.inv(x.T @ x)) * (residuals @ residuals) / (n - 3))
        block += abs(beta[1] - truth[1]) <= 1.96 * se_block[1]
        textbook += abs(beta[1] - truth[1]) <= 1.96 * se_text[1]
    return block / draws, textbook / draws


def test_block_standard_errors_hold_the_truth_where_the_textbook_ones_do_not() -> None:
    block, textbook = _coverage(200, 0.99)
    assert textbook < 0.3
    assert block > 0.75


def test_with_independent_errors_both_agree() -> None:
    block, textbook = _coverage(200, 0.0)
    assert abs(block - textbook) < 0.1
    assert block > 0.85


def test_a_singular_problem_is_not_determined() -> None:
    x = np.ones((100, 2))
    assert np.all(np.isinf(block_std_errors(x, np.zeros(100), 10)))


def test_a_wide_interval_is_flagged_in_words_and_a_fixed_value_is_not() -> None:
    params = {"J": 0.3, "tau_g": 20.0, "A": 0.3, "B": 1.0, "K": 2.0, "q_r": -1.4}
    sure = {"J": None, "tau_g": 0.1, "A": 0.01, "B": 0.01, "K": 0.01, "q_r": 0.005}
    assert uncertainty_flags(params, sure) == []
    loose = {**sure, "K": 0.3, "q_r": 0.04, "A": math.inf}
    flags = uncertainty_flags(params, loose)
    assert flags == [
        "A is not determined by this recording",
        "K uncertain: ± 29 % (95 %), more than 5 %",
        "q_r uncertain: ± 0.078 rad (95 %), more than 0.02 rad",
    ]


def test_a_spastic_leg_whose_stiffness_the_test_cannot_pin_down_is_flagged() -> None:
    # L03 of this draw: a spastic leg whose reflex brakes the swing; its K comes out 60 % off.
    leg = random_legs(6, seed=1)[3]
    assert leg.spastic
    record, _ = recorded_test(leg, CONDITIONS["clean"])
    ident = analyse(record)["identification"]
    truth = leg.plant.paper_symbols()
    assert abs(ident["params"]["K"] / truth["K"] - 1.0) > 0.05
    assert any(f.startswith("K uncertain") for f in ident["flags"]), ident["flags"]
