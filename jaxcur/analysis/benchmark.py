"""Throughput of the batch engine: seed-steps per second, compile time and peak memory.

A seed-step is one full agent step for one seed (world transition, RLS update, learning
progress of every pair, LSPI planning, selection, metrics); each timed run also makes the
host-side numerics checks `run_batch` makes at a chunk's end (`experiment.check_chunk`),
here once per `steps`, timed apart: "checks" is the share of compute time they add to a run
checked every `ExperimentConfig.chunk` steps, as `run_batch` does. Each (method, seeds)
case runs in a fresh process, so its compile time and peak memory are its own; the NumPy
reference runs in this process on one seed of the same work, for the speedup.
"""

from __future__ import annotations

import dataclasses
import multiprocessing
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, cast

import numpy as np


@dataclasses.dataclass(frozen=True)
class Case:
    method: str
    seeds: int
    steps: int
    dtype: str
    repeats: int
    devices: int | None  # CPU devices to spread the seeds over; None = one per core
    plugins: tuple[str, ...] = ()  # modules that register signals of their own
    family: tuple[str, ...] = ()  # the methods of the case's program (`method` among them)


def measure(case: Case) -> dict[str, Any]:
    """Runs one case (in the calling process, which must not have started JAX yet)."""
    from jaxcur.engine.devices import seed_devices, use_host_cores

    use_host_cores(case.devices)
    import jax

    from jaxcur.config import ExperimentConfig
    from jaxcur.core.params import agent_params
    from jaxcur.engine.experiment import (
        batched,
        check_chunk,
        make_run,
        pad_seeds,
        seed_keys,
        trace_slots,
    )

    family = case.family or (case.method,)
    config = ExperimentConfig(
        methods=family,
        seeds=case.seeds,
        steps=case.steps,
        dtype=case.dtype,
        plugins=case.plugins,
    )
    with jax.enable_x64(case.dtype == "float64"):
        params = agent_params(config.agent, case.dtype)
        init, advance = batched(make_run(config, case.method, family), case.steps)
        n_devices = len(seed_devices())
        ids = np.arange(case.seeds)
        seed_ids, params = pad_seeds(ids, params, n_devices)
        slots, _ = trace_slots([], len(seed_ids) // n_devices, n_devices)  # nothing traced
        alpha = np.asarray(params.alpha)[: case.seeds]
        keys = seed_keys(config.seed, seed_ids)
        which = np.int32(family.index(case.method))
        carry, _, _ = jax.block_until_ready(init(keys, params, case.steps, which))
        start = time.perf_counter()
        # `batched` gives jax.jit functions, typed as plain callables there
        program = cast("jax.stages.Wrapped", advance)
        compiled = program.lower(carry, params, slots, which).compile()
        compile_s = time.perf_counter() - start
        times, checks = [], []
        for _ in range(case.repeats):
            start = time.perf_counter()
            done, records = jax.block_until_ready(compiled(carry, params, slots, which))
            checked = time.perf_counter()
            check_chunk(case.method, case.dtype, done, records, ids, alpha, 0, case.steps)
            checks.append(time.perf_counter() - checked)
            times.append(time.perf_counter() - start)
    # run_batch checks at every chunk end: the share the checks take of a run in chunks of
    # the default size (ExperimentConfig.chunk), from the cost of one check measured here
    n_checks = -(-case.steps // ExperimentConfig.chunk)
    check_s = statistics.median(checks)
    return {
        "method": case.method,
        "seeds": case.seeds,
        "steps": case.steps,
        "dtype": case.dtype,
        "devices": n_devices,
        "seed_steps_per_s": case.seeds * case.steps / statistics.median(times),
        "compile_s": compile_s,
        "program_methods": len(family),
        "compile_per_method_s": compile_s / len(family),
        "check_share": n_checks * check_s / (statistics.median(times) - check_s),
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    }


def measure_in_child(case: Case) -> dict[str, Any]:
    """`measure` in a fresh process (its own JAX backend, compile cache and peak memory)."""
    with multiprocessing.get_context("spawn").Pool(1) as pool:
        return pool.apply(measure, (case,))


def reference_rate(method: str, steps: int, dtype: str) -> float | None:
    """Seed-steps per second of `jaxcur.reference.replay` on one seed of the same work (None: the
    reference has no NumPy version of `method`, a plugin's signal)."""
    import jax

    from jaxcur.reference import replay

    if method not in replay.SIGNALS:
        return None
    from jaxcur.core.params import AgentConfig, WorldConfig
    from jaxcur.engine.experiment import replay_draws, seed_keys

    n_blocks = WorldConfig().n_blocks
    with jax.enable_x64(dtype == "float64"):
        draws: dict[str, Any] = replay_draws(seed_keys(0, 1)[0], n_blocks, steps, dtype)
    start = time.perf_counter()
    replay.run(**draws, method=method, agent=AgentConfig(), n_blocks=n_blocks)
    return steps / (time.perf_counter() - start)


def job_run(args: list[str], run_dir: Path, cache: Path) -> dict[str, float]:
    """One `jaxcur-fig5` job in a fresh process, the compile cache in `cache`: its wall
    time and peak memory (that process's own, from wait4)."""
    command = [sys.executable, "-m", "jaxcur.apps.fig5", *args, "progress=false"]
    command += [f"hydra.run.dir={run_dir}", f"compile_cache={cache}"]
    start = time.perf_counter()
    with subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT) as child:
        assert child.stdout is not None
        output = child.stdout.read()
        _, status, usage = os.wait4(child.pid, 0)  # reaps the child, with its own rusage
        wall = time.perf_counter() - start
        child.returncode = code = os.waitstatus_to_exitcode(status)  # so Popen waits no more
    if code != 0:
        tail = output.decode(errors="replace")[-2000:]
        raise RuntimeError(f"the job {' '.join(command)} failed ({code}):\n{tail}")
    return {"wall_s": wall, "peak_rss_mb": usage.ru_maxrss / 1024}


def job_times(args: list[str] | tuple[str, ...] = ()) -> dict[str, Any]:
    """The default job end to end (`jaxcur-fig5` with `args`), cold then warm: first with
    an empty compile cache, then again with the cache the first run left, each in a fresh
    process and run directory (imports, compilation, the run, the checks and the writing
    of every result file).

    Returns:
      job_args, job_cold_s, job_warm_s, job_peak_rss_mb (the larger of the two runs') and
      job_cache_mb (what the cold run wrote into the cache).
    """
    from jaxcur.engine import compile_cache

    with tempfile.TemporaryDirectory(prefix="jaxcur-bench-") as tmp:
        root = Path(tmp)
        cold = job_run(list(args), root / "cold", root / "cache")
        cache_mb = compile_cache.size_bytes(root / "cache") / 2**20
        warm = job_run(list(args), root / "warm", root / "cache")
    return {
        "job_args": list(args),
        "job_cold_s": cold["wall_s"],
        "job_warm_s": warm["wall_s"],
        "job_peak_rss_mb": max(cold["peak_rss_mb"], warm["peak_rss_mb"]),
        "job_cache_mb": cache_mb,
    }


def peer_rate(method: str, seeds: int, steps: int) -> float | None:
    """Seed-steps per second of the batched NumPy peer (`jaxcur.reference.numpy_batch`: all seeds
    advanced together with NumPy arrays) on `seeds` seeds (None: it has no `method`)."""
    from jaxcur.reference import numpy_batch

    if method not in numpy_batch.METHODS:
        return None
    return numpy_batch.rate(seeds, steps, method)


def table(rows: list[dict[str, Any]]) -> str:
    """The rows as a Markdown table."""
    columns = ["method", "seeds", "steps", "devices", "seed-steps/s", "reference", "speedup"]
    columns += ["NumPy peer", "vs peer", "compile s", "methods", "compile s/method", "checks"]
    columns += ["peak RSS MB", "vs curiosity"]
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]

    def show(value: float | None, form: str, suffix: str = "") -> str:
        return "—" if value is None else format(value, form) + suffix

    for r in rows:
        lines.append(
            f"| {r['method']} | {r['seeds']} | {r['steps']} | {r['devices']} "
            f"| {r['seed_steps_per_s']:,.0f} | {show(r.get('reference_seed_steps_per_s'), ',.0f')} "
            f"| {show(r.get('speedup'), ',.0f', 'x')} "
            f"| {show(r.get('peer_seed_steps_per_s'), ',.0f')} "
            f"| {show(r.get('vs_peer'), ',.1f', 'x')} "
            f"| {r['compile_s']:.1f} | {r.get('program_methods', 1)} "
            f"| {r.get('compile_per_method_s', r['compile_s']):.1f} "
            f"| {100 * r['check_share']:.1f}% | {r['peak_rss_mb']:,.0f} "
            f"| {show(r.get('vs_curiosity'), '.2f')} |"
        )
    return "\n".join(lines)


def job_table(job: dict[str, Any]) -> str:
    """The default job's figures as a Markdown table."""
    args = " ".join(job["job_args"]) or "(defaults)"
    return (
        "| job | cold s | warm s | peak RSS MB | cache MB |\n|---|---|---|---|---|\n"
        f"| jaxcur-fig5 {args} | {job['job_cold_s']:.1f} | {job['job_warm_s']:.1f} "
        f"| {job['job_peak_rss_mb']:,.0f} | {job['job_cache_mb']:.1f} |"
    )


def run(
    methods: list[str],
    seeds: list[int],
    steps: int,
    dtype: str,
    repeats: int,
    reference_steps: int,
    devices: int | None,
    plugins: list[str] | tuple[str, ...] = (),
    rounds: int = 1,
    peer_steps: int = 100,
    job: bool = True,
    job_args: list[str] | tuple[str, ...] = (),
    shared: bool = True,
    log: Any = print,
) -> dict[str, Any]:
    """Every (method, seeds) case, with the reference rate and speedup added, the batched
    NumPy peer's rate at the same seeds and the ratio to it, and each case's throughput
    relative to curiosity's at the same seeds (`vs_curiosity`) when curiosity is measured
    too; then, with `job`, the default job end to end, cold and warm (`job_times`). With
    `shared`, every case runs its method in the one program of all `methods`, as a job of
    those methods does; its compile time is that program's (`compile_per_method_s`: over the
    methods).

    With `rounds` > 1 every case is measured that many times, the cases alternating (round 1
    of every case, then round 2, ...), and a case reports the median over its rounds (each
    round's figure in `rounds_seed_steps_per_s`): on a shared machine whose speed drifts,
    the cases are then compared at the same moments.

    Returns:
      {"cases": one row per case, "job": the job's figures or None}.
    """
    refs = {}
    for method in methods:
        refs[method] = ref = reference_rate(method, reference_steps, dtype)
        log(f"{method}: NumPy reference " + ("none" if ref is None else f"{ref:,.0f} seed-steps/s"))
    measured: dict[tuple[str, int], list[dict[str, Any]]] = {}
    for round_ in range(rounds):
        for method in methods:
            for n in seeds:
                family = tuple(methods) if shared else ()
                case = Case(method, n, steps, dtype, repeats, devices, tuple(plugins), family)
                row = measure_in_child(case)
                measured.setdefault((method, n), []).append(row)
                log(
                    f"round {round_ + 1}/{rounds}: {method} x {n} seeds: "
                    f"{row['seed_steps_per_s']:,.0f} seed-steps/s, compile "
                    f"{row['compile_s']:.1f} s, peak {row['peak_rss_mb']:,.0f} MB"
                )
    rows = []
    for (method, n), runs in measured.items():
        rates = [r["seed_steps_per_s"] for r in runs]
        row = dict(runs[rates.index(sorted(rates)[(len(rates) - 1) // 2])])  # a median round
        row["seed_steps_per_s"] = statistics.median(rates)
        row["rounds_seed_steps_per_s"] = rates
        row["reference_seed_steps_per_s"] = ref = refs[method]
        row["speedup"] = None if ref is None else row["seed_steps_per_s"] / ref
        row["peer_seed_steps_per_s"] = peer = peer_rate(method, n, peer_steps)
        row["vs_peer"] = None if peer is None else row["seed_steps_per_s"] / peer
        if peer is not None:
            log(f"{method} x {n} seeds: batched NumPy peer {peer:,.0f} seed-steps/s")
        rows.append(row)
    curiosity = {r["seeds"]: r["seed_steps_per_s"] for r in rows if r["method"] == "curiosity"}
    for row in rows:
        base = curiosity.get(row["seeds"])
        row["vs_curiosity"] = None if base is None else row["seed_steps_per_s"] / base
    times = None
    if job:
        log(f"the default job, cold and warm: jaxcur-fig5 {' '.join(job_args)}")
        times = job_times(job_args)
        log(f"cold {times['job_cold_s']:.1f} s, warm {times['job_warm_s']:.1f} s")
    return {"cases": rows, "job": times}


def summary(measured: dict[str, Any]) -> dict[str, Any]:
    """The JSON line: the largest seed count measured for the first method, and the job's
    figures (null when it was not run)."""
    rows = measured["cases"]
    first = [r for r in rows if r["method"] == rows[0]["method"]]
    top = max(first, key=lambda r: r["seeds"])
    keys = (
        *("method", "seeds", "steps", "seed_steps_per_s", "reference_seed_steps_per_s"),
        *("speedup", "peer_seed_steps_per_s", "vs_peer", "compile_s", "vs_curiosity"),
        *("program_methods", "compile_per_method_s"),
        *("check_share", "peak_rss_mb"),
    )
    out = {k: top.get(k) for k in keys}
    job = measured["job"] or {}
    for key in ("job_cold_s", "job_warm_s", "job_peak_rss_mb", "job_cache_mb"):
        out[key] = job.get(key)
    return {k: float(np.round(v, 3)) if isinstance(v, float) else v for k, v in out.items()}
