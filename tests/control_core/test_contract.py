"""The contract: one definition of the sample row, its flags, events and outcomes."""

from __future__ import annotations

import json
import math

import numpy as np

from control_core.contract import (
    ANALOG_FIELDS,
    FIELD_INDEX,
    SAMPLE_DESCRIPTIONS,
    SAMPLE_FIELDS,
    SAMPLE_UNITS,
    Outcome,
    SampleFlag,
    contract_description,
    error_rad,
    finite_or_none,
    gain_limit_names,
    sample_dict,
)
from control_core.controllers.gains import KD_LIMIT_BIT, KI_LIMIT_BIT, KP_LIMIT_BIT
from sessions.status import SessionStatus


def test_every_field_has_a_unit_a_description_and_an_index() -> None:
    assert set(SAMPLE_UNITS) == set(SAMPLE_FIELDS) == set(SAMPLE_DESCRIPTIONS)
    assert [FIELD_INDEX[name] for name in SAMPLE_FIELDS] == list(range(len(SAMPLE_FIELDS)))
    assert SAMPLE_FIELDS[2:11] == ANALOG_FIELDS and "flags" not in ANALOG_FIELDS
    for name in SAMPLE_FIELDS:
        unit = SAMPLE_UNITS[name]
        assert not name.endswith("_rad") or unit == "rad", name


def test_flags_are_distinct_bits_and_the_laws_use_them() -> None:
    bits = [int(f) for f in SampleFlag if f is not SampleFlag.NONE]
    assert all(b & (b - 1) == 0 for b in bits) and len(set(bits)) == len(bits)
    assert (KP_LIMIT_BIT, KI_LIMIT_BIT, KD_LIMIT_BIT) == (SampleFlag.KP_LIMIT, SampleFlag.KI_LIMIT, SampleFlag.KD_LIMIT)
    assert gain_limit_names(int(SampleFlag.KD_LIMIT | SampleFlag.KP_LIMIT | SampleFlag.SAFE_STOP)) == ["kp", "kd"]


def test_error_is_desired_minus_measured_for_scalars_and_arrays() -> None:
    assert math.isclose(error_rad(-0.5, -0.7), 0.2)
    np.testing.assert_allclose(error_rad(np.array([0.0, 1.0]), np.array([0.5, 0.5])), [-0.5, 0.5])


def test_sample_dict_names_the_tuple() -> None:
    sample = (3, 0.003, -0.8, -0.81, 0.1, 2.0, -0.8, 300.0, 2.0, 7.0, math.nan, 6)
    named = sample_dict(sample)
    assert named["tick"] == 3 and named["flags"] == 6 and list(named) == list(SAMPLE_FIELDS)


def test_non_finite_values_become_null_everywhere() -> None:
    value = {"a": math.nan, "b": [1.0, math.inf, np.float32(2.5)], 3: (np.nan,), "c": np.array([1.0, np.nan])}
    assert finite_or_none(value) == {"a": None, "b": [1.0, None, 2.5], "3": [None], "c": [1.0, None]}
    json.dumps(finite_or_none(value), allow_nan=False)


def test_every_outcome_is_a_session_status_and_the_store_adds_its_own() -> None:
    assert {str(o) for o in Outcome} <= {str(s) for s in SessionStatus}
    assert {str(s) for s in SessionStatus} - {str(o) for o in Outcome} == {"starting", "running", "aborted", "refused"}


def test_description_is_plain_json() -> None:
    doc = json.loads(json.dumps(contract_description(), allow_nan=False))
    assert [f["name"] for f in doc["sample_fields"]] == list(SAMPLE_FIELDS)
    assert doc["flags"]["SAFE_STOP"] == int(SampleFlag.SAFE_STOP)
    assert doc["outcomes"] == [str(o) for o in Outcome]
