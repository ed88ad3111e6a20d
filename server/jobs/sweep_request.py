"""From a ``POST /api/sweeps`` body to a checked sweep configuration, before anything runs.

The body is the sweep's TOML document as JSON (``sweep``, ``subjects``, ``parameters``,
``supervisor``; see docs/sweep.md), with one addition: a population may name a stored
subject, ``{"subject_id": 3, "spread": 0.2}`` ("this patient +- 20 %"), which becomes
that subject's plant values and limits. The document is written as TOML and checked by
the same parser as ``orthosis sweep --config`` (:func:`sweeps.config.parse_config`),
then against the memory available (:func:`sweeps.budget.check_memory`) and the
API's own size limit. Every refusal is a 422 whose ``loc`` names the field in the body
(parameter names keep their dot: ``["body", "parameters", "plant.J", "min"]``).
"""

from __future__ import annotations

from typing import Any

from control_core.validation import ParameterError
from server.convert import subject_out
from server.errors import field_error
from sessions.errors import NotFoundError
from sessions.store_roles import HistoryStore

MAX_API_CASES = 20_000
"""Most cases per population a sweep asked through the API may have (larger ones: ``orthosis sweep``)."""


def sweep_loc(field: str) -> tuple[str, ...]:
    """The body ``loc`` of a configuration field (``parameters.plant.J.min`` -> body, parameters, plant.J, min)."""
    parts = [p for p in field.split(".") if p]
    out: list[str] = ["body"]
    i = 0
    while i < len(parts):
        if out[-1] == "parameters" and i + 1 < len(parts):
            out.append(f"{parts[i]}.{parts[i + 1]}")
            i += 2
        elif out[-1] == "plant" and parts[i] == "plant" and i + 1 < len(parts):
            out.append(parts[i + 1])  # a population's plant value, checked as parameter plant.<symbol>
            i += 2
        else:
            out.append(parts[i])
            i += 1
    return tuple(out)


def _stored_subject(name: str, table: dict[str, Any], store: HistoryStore) -> dict[str, Any]:
    """A population naming ``subject_id``: the subject's plant values and limits in its place."""
    where = ("body", "subjects", name, "subject_id")
    subject_id = table["subject_id"]
    if isinstance(subject_id, bool) or not isinstance(subject_id, int) or subject_id < 1:
        raise field_error(where, f"must be a subject id, got {subject_id!r}")
    if "around" in table or "plant" in table:
        raise field_error(where, "names the population's subject: give it, 'around' or 'plant', not two of them")
    try:
        subject = subject_out(store.queries.get_subject(subject_id))
    except NotFoundError:
        raise field_error(where, f"no subject {subject_id}") from None
    if subject["plant"] is None:
        raise field_error(where, f"subject {subject_id}'s values do not give a plant; correct the subject first")
    rest = {k: v for k, v in table.items() if k != "subject_id"}
    given = rest.pop("limits", {})
    if not isinstance(given, dict):
        raise field_error(("body", "subjects", name, "limits"), "must be a table of limits")
    return {"plant": subject["plant"], "limits": {**subject["limits"], **given}, **rest}


def resolve_subjects(doc: dict[str, Any], store: HistoryStore) -> dict[str, Any]:
    """``doc`` with every ``subject_id`` population replaced by the stored subject's values."""
    subjects = doc.get("subjects")
    if not isinstance(subjects, dict):
        return doc
    resolved = {
        name: _stored_subject(name, table, store) if isinstance(table, dict) and "subject_id" in table else table
        for name, table in subjects.items()
    }
    return {**doc, "subjects": resolved}


def check_sweep(doc: dict[str, Any], store: HistoryStore) -> tuple[str, dict[str, Any]]:
    """The TOML text of a checked sweep and what its listing shows.

    Raises:
        RequestValidationError: A field is refused (422 naming it), before anything runs.
    """
    from sweeps.budget import check_memory
    from sweeps.config import parse_config
    from sweeps.toml_text import dumps

    resolved = resolve_subjects(doc, store)
    try:
        text = dumps(resolved)
        config = parse_config(text)
        if config.cases > MAX_API_CASES:
            raise ParameterError(
                "sweep.cases", f"at most {MAX_API_CASES} cases through the API (got {config.cases}); "
                "run larger sweeps with 'orthosis sweep'",
            )  # fmt: skip
        check_memory(config)
    except ParameterError as exc:
        raise field_error(sweep_loc(exc.field), exc.reason) from None
    info = {
        "cases": config.cases,
        "chunks": config.n_chunks,
        "populations": [p.name for p in config.populations],
        "laws": list(config.laws),
        "tests": list(config.tests),
        "sensitivity": config.sensitivity,
        "seed": config.seed,
    }
    return text, info
