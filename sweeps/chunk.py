"""One chunk of a sweep: draw its cases, simulate every law and test, return its rows.

A chunk depends only on the configuration and its index: Monte Carlo draws come from
``default_rng([seed, chunk])``, a Saltelli design from the master seed (the chunk takes
its rows), and the simulator's random inputs from the seed and each case's index. So a
chunk computed on a Dask worker, after a resume or in one process gives the same rows.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any

import numpy as np

from control_core.batch import NONIDEALITY_FIELDS, BatchCase, NonIdealities, simulate_batch
from control_core.controllers import AdaptationRates, controller_preset
from control_core.plant import EncoderParams, PlantParams
from control_core.safety import SafetyLimits
from control_core.trajectories import BaseTrajectory, SafetyStep, Sine
from control_core.wearer import PAPER_DISTURBANCE, RELAXED
from paper.experiments import against_motion_wearer, burst_window_s
from sweeps.config import TESTS, Population, SweepConfig
from sweeps.distributions import FloatArray
from sweeps.parameters import PLANT_FIELDS, domains

Columns = dict[str, Any]

TEST_METRICS: dict[str, tuple[str, ...]] = {
    "tracking": ("rmse_rad", "max_abs_error_rad", "max_abs_torque_nm", "saturated_fraction", "kp_limit_hits",
                 "ki_limit_hits", "kd_limit_hits", "final_kp", "final_ki", "final_kd", "stale_fraction"),
    "safety": ("rmse_rad", "overshoot_rad", "peak_speed_towards_target_rad_s", "reach_time_s", "max_abs_torque_nm",
               "saturated_fraction"),
    "disturbance": ("rmse_rad", "max_abs_error_in_window_rad", "max_abs_deviation_in_window_rad",
                    "max_abs_wearer_torque_nm"),
}  # fmt: skip
"""Metrics kept per test (column ``<test>.<metric>``), besides the trip columns."""
TRIP_METRICS: tuple[str, ...] = ("tripped", "trip_time_s", "trip_reason", "diverged")


@functools.lru_cache(maxsize=4)
def saltelli_design(seed: int, n_factors: int, base: int) -> FloatArray:
    """The unit-cube Saltelli design (SALib, first and total order): base x (factors + 2) rows."""
    from SALib.sample import sobol

    problem = {"num_vars": n_factors, "names": [f"x{i}" for i in range(n_factors)], "bounds": [[0.0, 1.0]] * n_factors}
    return np.asarray(sobol.sample(problem, base, calc_second_order=False, scramble=True, seed=seed), dtype=np.float64)


def chunk_range(config: SweepConfig, chunk: int) -> tuple[int, int]:
    """First and one-past-last case index of ``chunk``."""
    start = chunk * config.chunk_size
    return start, min(config.cases, start + config.chunk_size)


def unit_samples(config: SweepConfig, chunk: int) -> FloatArray:
    """Points of the unit cube (cases, factors) of the chunk's cases."""
    start, stop = chunk_range(config, chunk)
    if config.sensitivity:
        return saltelli_design(config.seed, len(config.factors), config.base_samples)[start:stop]
    return np.random.default_rng([config.seed, chunk]).random((stop - start, len(config.factors)))


def case_values(config: SweepConfig, pop: Population, u: FloatArray) -> dict[str, FloatArray]:
    """Every parameter's value for the cases at unit points ``u`` of population ``pop``."""
    doms = domains(config.preset)
    out: dict[str, FloatArray] = {}
    for name, dist in pop.distributions.items():
        col = u[:, config.factors.index(name)] if name in config.factors else np.zeros(u.shape[0])
        values = dist.ppf(col, doms[name])
        out[name] = np.round(values) if doms[name].integer else values
    return out


def _trajectory(config: SweepConfig, test: str, v: dict[str, float]) -> BaseTrajectory:
    centre, amplitude, period = v["trajectory.centre_rad"], v["trajectory.amplitude_rad"], v["trajectory.period_s"]
    duration = config.durations_s[test]
    if test == "safety":
        switch, final = v["trajectory.switch_time_s"], v["trajectory.final_rad"]
        return SafetyStep(centre, amplitude, period, switch, final, duration)
    return Sine(centre, amplitude, period, duration)


def _nonideal(v: dict[str, float]) -> NonIdealities:
    fields = {f: v[f"nonideal.{f}"] for f in NONIDEALITY_FIELDS}
    # A breakaway level below the kinetic one means no extra static friction.
    fields["orthosis_breakaway_nm"] = max(fields["orthosis_breakaway_nm"], fields["orthosis_friction_nm"])
    return NonIdealities(**fields)


def _case(config: SweepConfig, pop: Population, law: str, test: str, v: dict[str, float], group: int) -> BatchCase:
    plant = PlantParams(
        **{PLANT_FIELDS[s]: v[f"plant.{s}"] for s in PLANT_FIELDS},
        torque_limit_nm=pop.subject.torque_limit_nm, stick_slip=config.friction == "stick_slip",
    )  # fmt: skip
    ctrl = dataclasses.replace(
        controller_preset(law, config.preset),
        kp=v["controller.kp"], ki=v["controller.ki"], kd=v["controller.kd"], h_s=v["controller.h_s"],
        force_limit_nm=v["controller.force_limit_nm"],
        adaptation=AdaptationRates(v["controller.lambda_kp"], v["controller.lambda_ki"], v["controller.lambda_kd"]),
    )  # fmt: skip
    traj = _trajectory(config, test, v)
    safety = None
    if config.supervisor:
        rom = SafetyLimits(rom_min_rad=pop.subject.rom_min_rad, rom_max_rad=pop.subject.rom_max_rad)
        safety = dataclasses.replace(rom, **config.limits)
    return BatchCase(
        plant, ctrl, traj,
        encoder=EncoderParams(int(v["encoder.counts_per_rev"]), v["encoder.velocity_cutoff_hz"]),
        initial_velocity_rad_s=traj.velocity(0.0), nonideal=_nonideal(v), safety=safety, noise_group=group,
    )  # fmt: skip


def _disturbed(case: BatchCase, v: dict[str, float], pair: int) -> tuple[BatchCase, BatchCase]:
    assert isinstance(case.trajectory, Sine)
    wearer = dataclasses.replace(PAPER_DISTURBANCE, max_torque_nm=v["wearer.max_torque_nm"])
    wearer = against_motion_wearer(wearer, case.trajectory)
    window = burst_window_s(wearer)
    relaxed = dataclasses.replace(case, wearer=RELAXED, window_s=window)
    return dataclasses.replace(case, wearer=wearer, window_s=window, pair_row=pair), relaxed


def inputs_seed(config: SweepConfig, test: str) -> int:
    """Seed of the simulator's random inputs in ``test`` (from the master seed)."""
    return int(np.random.SeedSequence([config.seed, 1 + TESTS.index(test)]).generate_state(1)[0])


def run_chunk(config: SweepConfig, chunk: int, *, backend: str = "auto", threads: int | None = None) -> Columns:
    """Simulate the chunk's cases under every law and test; one row per (population, case, law)."""
    if threads is not None and backend != "numpy":
        import numba

        numba.set_num_threads(max(1, min(threads, numba.config.NUMBA_NUM_THREADS)))  # type: ignore[attr-defined]
    start, stop = chunk_range(config, chunk)
    u = unit_samples(config, chunk)
    values = [case_values(config, pop, u) for pop in config.populations]
    shared = all(
        {k: d for k, d in p.distributions.items() if k.startswith("nonideal.")}
        == {k: d for k, d in config.populations[0].distributions.items() if k.startswith("nonideal.")}
        for p in config.populations
    )
    keys = [(p, i, law) for p in range(len(config.populations)) for i in range(stop - start) for law in config.laws]
    cols: Columns = {
        "case": np.array([start + i for _, i, _ in keys], dtype=np.int64),
        "chunk": np.full(len(keys), chunk, dtype=np.int64),
        "subject": [config.populations[p].name for p, _, _ in keys],
        "law": [law for _, _, law in keys],
    }
    for name in config.populations[0].distributions:
        cols[name] = np.array([values[p][name][i] for p, i, _ in keys])
    for test in config.tests:
        cases: list[BatchCase] = []
        for p, i, law in keys:
            v = {name: float(col[i]) for name, col in values[p].items()}
            group = start + i if shared else (start + i) * len(config.populations) + p
            case = _case(config, config.populations[p], law, test, v, group)
            if test == "disturbance":
                pushed, relaxed = _disturbed(case, v, len(cases) + 1)
                cases += [pushed, relaxed]
            else:
                cases.append(case)
        res = simulate_batch(
            cases, duration_s=config.durations_s[test], seed=inputs_seed(config, test), backend=backend
        )
        rows = slice(0, None, 2) if test == "disturbance" else slice(None)
        for metric in (*TEST_METRICS[test], *TRIP_METRICS):
            cols[f"{test}.{metric}"] = np.asarray(res.metrics[metric])[rows]
        if test == "disturbance":
            cols["disturbance.relaxed_tripped"] = np.asarray(res.metrics["tripped"])[1::2]
    return cols
