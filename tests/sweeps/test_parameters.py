"""Every parameter a sweep can vary has its words and unit, for the Population page."""

from __future__ import annotations

from sweeps.parameters import LABELS, domains


def test_every_parameter_has_a_label_in_words() -> None:
    for preset in ("default", "paper"):
        names = set(domains(preset))
        assert names <= set(LABELS), sorted(names - set(LABELS))
    assert set(LABELS) <= set(domains("default"))  # no label for a parameter that is gone
    assert not [label for label in LABELS.values() if "_" in label.replace("q_r", "") or "." in label]
