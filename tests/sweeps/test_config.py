"""Sweep configuration: distributions, populations and every refusal before anything runs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from control_core.subject import subject_preset
from control_core.validation import ParameterError
from orthosis.cli import main
from sweeps.budget import GIB, check_memory, estimate
from sweeps.config import parse_config
from sweeps.distributions import Distribution, Domain

HEAD = """
[sweep]
cases = 8
chunk_size = 4
[subjects.A]
around = "A"
"""


def _refusal(text: str) -> ParameterError:
    with pytest.raises(ParameterError) as err:
        parse_config(text)
    return err.value


@pytest.mark.parametrize(
    ("extra", "field", "words"),
    [
        (
            '[parameters]\n"plant.J" = { dist = "uniform", min = -0.1, max = 0.4 }',
            "parameters.plant.J",
            "domain (0, 10]",
        ),
        ('[parameters]\n"plant.J" = -0.3', "parameters.plant.J", "outside"),
        ('[parameters]\n"plant.K" = { dist = "uniform", min = 4.0, max = 2.0 }', "parameters.plant.K", "below max"),
        (
            '[parameters]\n"plant.B" = { dist = "normal", mean = 1.0, sigma = 0.0 }',
            "parameters.plant.B.sigma",
            "positive",
        ),
        ('[parameters]\n"plant.B" = { dist = "normal", mean = 0.2, sigma = 0.5 }', "parameters.plant.B", "of its mass"),
        (
            '[parameters]\n"plant.q_r" = { dist = "lognormal", median = 1.0, sigma = 0.2 }',
            "parameters.plant.q_r",
            "lognormal",
        ),
        ('[parameters]\n"plant.A" = { dist = "beta", a = 1 }', "parameters.plant.A.dist", "unknown distribution"),
        (
            '[parameters]\n"plant.A" = { dist = "uniform", min = 0.1, top = 0.2 }',
            "parameters.plant.A.top",
            "takes max, min",
        ),
        (
            '[parameters]\n"controller.kp" = { dist = "uniform", min = 10.0, max = 400.0 }',
            "parameters.controller.kp",
            "[50, 1000]",
        ),
        (
            '[parameters.nonideal]\nbacklash_rad = { dist = "uniform", min = 0.0, max = 0.5 }',
            "parameters.nonideal.backlash_rad",
            "max 0.5",
        ),
    ],
)
def test_impossible_distributions_are_refused_naming_the_field(extra: str, field: str, words: str) -> None:
    err = _refusal(HEAD + extra)
    assert err.field == field
    assert words in err.reason


def test_an_unknown_parameter_is_named_with_the_known_ones() -> None:
    err = _refusal(HEAD + '[parameters]\n"plant.inertia" = 0.4')
    assert err.field == "parameters.plant.inertia"
    assert "unknown parameter" in err.reason
    assert "plant.J" in err.reason and "nonideal.backlash_rad" in err.reason


@pytest.mark.parametrize(
    ("text", "field"),
    [
        ("[sweep]\ncases = 0\n[subjects.A]\naround = 'A'", "sweep.cases"),
        ("[sweep]\nlaws = ['pid', 'lqr']\n[subjects.A]\naround = 'A'", "sweep.laws"),
        ("[sweep]\nspeed = 3\n[subjects.A]\naround = 'A'", "sweep.speed"),
        ("[sweep]\ncases = 4", "subjects"),
        ("[subjects.C]\naround = 'C'", "subjects.C.around"),
        ("[subjects.A]\naround = 'A'\nspread = 1.5", "subjects.A.spread"),
        ("[subjects.X]\nplant = { J = 0.4 }", "subjects.X.plant"),
        (
            "[subjects.A]\naround = 'A'\n[supervisor]\ntracking_error_limit_rad = -1",
            "supervisor.tracking_error_limit_rad",
        ),
        ("[subjects.A]\naround = 'A'\n[extras]\nx = 1", "extras"),
        ("[sweep\ncases = 3", "config"),
    ],
)
def test_bad_sweep_tables_are_refused(text: str, field: str) -> None:
    assert _refusal(text).field == field


def test_spread_is_a_uniform_band_around_the_subjects_plant() -> None:
    cfg = parse_config(HEAD.replace('around = "A"', 'around = "B"\nspread = 0.2'))
    pop = cfg.populations[0]
    plant = subject_preset("B").plant().paper_symbols()
    for symbol, value in plant.items():
        d = pop.distributions[f"plant.{symbol}"]
        assert d.kind == "uniform"
        assert (d.a, d.b) == pytest.approx((value - 0.2 * abs(value), value + 0.2 * abs(value)))
    assert cfg.factors == tuple(f"plant.{s}" for s in plant)


def test_explicit_plant_values_and_parameter_overrides() -> None:
    text = """
[sweep]
cases = 4
[subjects.lab]
plant = { J = 0.5, tau_g = 12.0, A = 0.2, B = 1.1, K = 2.5, q_r = -1.3 }
spread = 0.1
[parameters]
"plant.K" = { dist = "normal", mean = 2.5, sigma = 0.3 }
"nonideal.actuator_delay_s" = 0.002
"""
    pop = parse_config(text).populations[0]
    assert pop.distributions["plant.J"].a == pytest.approx(0.45)
    assert pop.distributions["plant.K"] == Distribution("normal", 2.5, 0.3)
    assert pop.distributions["nonideal.actuator_delay_s"] == Distribution("constant", 0.002)


def test_distributions_map_the_unit_interval_within_their_domain() -> None:
    u = np.linspace(0.0, 1.0, 1001)
    positive = Domain(0.0, 10.0, lo_open=True)
    normal = Distribution("normal", 0.3, 0.1).ppf(u, positive)
    assert np.all(normal > 0.0) and np.median(normal) == pytest.approx(0.3, abs=1e-3)
    logn = Distribution("lognormal", 2.0, 0.5).ppf(u, positive)
    assert np.median(logn) == pytest.approx(2.0, rel=1e-3) and np.all(np.diff(logn) > 0)
    uni = Distribution("uniform", 1.0, 3.0).ppf(u, positive)
    assert uni[500] == pytest.approx(2.0) and uni.min() >= 1.0 and uni.max() <= 3.0


def test_sensitivity_sizes_the_saltelli_design() -> None:
    cfg = parse_config(
        HEAD.replace("cases = 8", "cases = 300\nsensitivity = true").replace('"A"\n', '"A"\nspread = 0.1\n')
    )
    d = len(cfg.factors)
    assert d == 6
    assert cfg.base_samples == 32 and cfg.cases == 32 * (d + 2)


def test_a_sweep_too_large_for_memory_is_refused_with_the_numbers() -> None:
    cfg = parse_config(HEAD.replace("cases = 8", "cases = 2000000"))
    need = estimate(cfg).total_bytes
    with pytest.raises(ParameterError) as err:
        check_memory(cfg, available=4 * GIB)
    assert err.value.field == "sweep.cases"
    assert f"{need / GIB:.1f} GiB" in err.value.reason and "4.0 GiB available" in err.value.reason
    small = parse_config(HEAD)
    assert check_memory(small, available=4 * GIB).total_bytes < 4 * GIB


def test_cli_prints_one_error_line_and_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cfg = tmp_path / "sweep.toml"
    cfg.write_text(HEAD + '[parameters]\n"plant.J" = { dist = "uniform", min = 0.5, max = 0.2 }\n', encoding="utf-8")
    code = main(["sweep", "--config", str(cfg), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert err == ["error: parameters.plant.J: min (0.5) must be below max (0.2)"]
    assert not (tmp_path / "out").exists()
    assert main(["sweep", "--config", str(tmp_path / "missing.toml"), "--out", str(tmp_path / "o")]) == 2
    assert capsys.readouterr().err.startswith("error: --config: cannot read")
    good = tmp_path / "good.toml"
    good.write_text(HEAD, encoding="utf-8")
    assert main(["sweep", "--config", str(good), "--out", str(tmp_path / "o"), "--cluster", "nowhere"]) == 2
    assert (
        capsys.readouterr().err.strip() == "error: --cluster: expected an address like tcp://host:8786, got 'nowhere'"
    )
    assert not (tmp_path / "o").exists()


def test_digest_follows_what_changes_results() -> None:
    a, b = parse_config(HEAD), parse_config(HEAD.replace("cases = 8", "cases = 8\nseed = 1"))
    assert a.digest() != b.digest()
    assert a.digest() == parse_config(HEAD + "\n# a comment\n").digest()
    assert a.n_chunks == 2


def test_a_population_takes_its_patients_limits() -> None:
    text = '[sweep]\ncases = 4\n[subjects.P]\naround = "B"\nlimits = { rom_min_rad = -1.6, torque_limit_nm = 12.0 }\n'
    (pop,) = parse_config(text).populations
    assert (pop.subject.rom_min_rad, pop.subject.torque_limit_nm) == (-1.6, 12.0)
    assert pop.subject.rom_max_rad == subject_preset("B").rom_max_rad
    assert parse_config(text).digest() != parse_config(text.replace("12.0", "13.0")).digest()
    bad = _refusal(text.replace("rom_min_rad = -1.6", "rom_min_rad = 0.5"))
    assert bad.field == "subjects.P.limits.rom_min_rad"


def test_a_document_written_as_toml_reads_back_the_same() -> None:
    import tomllib

    from sweeps.toml_text import dumps

    doc = {
        "sweep": {"cases": 5, "laws": ["pid", "apsmc"], "supervisor": True, "tracking_duration_s": 1e-05},
        "subjects": {"S 1": {"plant": {"J": 0.4, "q_r": -1.4}, "limits": {}}},
        "parameters": {"plant.J": {"dist": "uniform", "min": 0.3, "max": 0.5}},
    }
    assert tomllib.loads(dumps(doc)) == doc
    with pytest.raises(ParameterError) as err:
        dumps({"sweep": {"cases": None}})
    assert err.value.field == "sweep.cases"
