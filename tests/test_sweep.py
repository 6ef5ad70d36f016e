"""Monte Carlo and design-grid sweeps (eha_design.sweep) on real Dask clusters.

Independent truths: the per-run path (:func:`eha_design.simulate.simulate` and
:mod:`eha_design.metrics`) for every batch metric; exact binomial coverage for the intervals;
closed forms of Clopper-Pearson at k = 0; the same sweep inline, on a LocalCluster and on a
scheduler and worker started as separate processes, which must agree bit for bit.
"""

from __future__ import annotations

import math
import os
import socket
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from eha_design.errors import ParameterError
from eha_design.sim.run import EndStopWarning, simulate
from eha_design.sweep import (
    CLUSTER_CONFIG,
    SweepSpec,
    binomial_interval,
    local_cluster,
    parse_distribution,
    parse_grid_axis,
    parse_scenario,
    parse_spec,
    rank_drivers,
    run_sweep,
    sample_models,
    sample_values,
)
from eha_design.sweep.spec import apply_grid_point

distributed = pytest.importorskip("distributed")
_ENV_AT_IMPORT = dict(os.environ)


def _spec(model, runs=12, **kw):
    return SweepSpec(
        model, None, runs=runs, seed=7,
        parameters=(parse_distribution("load.mass", "pct:20"),
                    parse_distribution("load.force", "uniform:3000:7000"),
                    parse_distribution("cylinder.bulk_modulus", "lognormal:7e8:0.2")),
        scenarios=(parse_scenario("step:0.1"), parse_scenario("load-step:0.1")),
        specs=(parse_spec("overshoot_pct<=0.5"), parse_spec("settling_time_s<=0.8")),
        duration=0.5, **kw)


def _same(a, b):
    assert list(a.columns) == list(b.columns)
    for k in a.columns:
        assert np.array_equal(a.columns[k], b.columns[k], equal_nan=True), k


@pytest.fixture(scope="module")
def inline_result(model):
    return run_sweep(_spec(model), inline=True)


@pytest.fixture(scope="module")
def local_client():
    from distributed import Client

    # the cluster run_sweep starts by default: a real LocalCluster, dask's background work rare
    with local_cluster(2) as cluster, Client(cluster) as client:
        yield client


# --------------------------------------------------------------------------- statistics


def test_clopper_pearson_closed_forms():
    # k = 0: upper = 1 - (alpha/2)^(1/n); k = n: lower = (alpha/2)^(1/n) (beta quantiles)
    ci0 = binomial_interval(0, 50)
    assert ci0.low == 0.0 and ci0.high == pytest.approx(1 - 0.025 ** (1 / 50), rel=1e-12)
    cin = binomial_interval(50, 50)
    assert cin.high == 1.0 and cin.low == pytest.approx(0.025 ** (1 / 50), rel=1e-12)


@pytest.mark.parametrize("method,at_least", [("clopper-pearson", True), ("wilson", False)])
def test_interval_coverage_is_exact_binomial(method, at_least):
    # Exact coverage sum_k pmf(k) [p in CI(k)]: Clopper-Pearson never below 95 %; Wilson
    # oscillates around 95 % (0.92-0.98 here; a wrong z, e.g. 1, would give about 0.68).
    n = 40
    cis = [binomial_interval(k, n, method=method) for k in range(n + 1)]
    for p in (0.1, 0.3, 0.5, 0.8):
        cover = sum(stats.binom.pmf(k, n, p) for k, c in enumerate(cis) if c.low <= p <= c.high)
        if at_least:
            assert cover >= 0.95 - 1e-12, (p, cover)
        else:
            assert 0.92 <= cover <= 0.98, (p, cover)


def test_interval_rejects_bad_counts():
    with pytest.raises(ParameterError, match="passed"):
        binomial_interval(5, 3)
    with pytest.raises(ParameterError, match="method"):
        binomial_interval(1, 3, method="normal")


def test_rank_drivers_finds_the_parameter_that_decides():
    rng = np.random.default_rng(0)
    a, b = rng.uniform(size=300), rng.uniform(size=300)
    fail = (a > 0.7).astype(float)  # only a decides
    d = rank_drivers({"b": b, "a": a}, fail)
    assert d[0].parameter == "a" and d[0].rho > 0.5 and d[0].p_value < 1e-10
    assert abs(d[1].rho) < 0.2


# --------------------------------------------------------------------------- specification


def test_forms_are_validated_naming_the_input(model):
    with pytest.raises(ParameterError, match="load.mas"):
        parse_distribution("load.mas", "pct:10")
    with pytest.raises(ParameterError, match="LOW < HIGH"):
        parse_distribution("load.mass", "uniform:300:200")
    with pytest.raises(ParameterError, match="unknown metric"):
        parse_spec("overshot<=1")
    with pytest.raises(ParameterError, match="stroke"):
        parse_scenario("sine:0.6:1")
    with pytest.raises(ParameterError, match="no field"):
        apply_grid_point(_spec(model).design, {"dvsmc.xi_maxx": 0.5})
    with pytest.raises(ParameterError, match="sample 0 of the sweep.*load.mass"):
        sample_models(model, [parse_distribution("load.mass", "normal:-300:1")], 1)
    # the sweep's own (array) path refuses the same draw with the same message, naming the
    # first bad sample of the chunk: normal(100, 100) is negative 16 % of the time
    spec = SweepSpec(model, None, runs=50, seed=0, duration=0.05,
                     parameters=(parse_distribution("load.mass", "normal:100:100"),),
                     scenarios=(parse_scenario("step:0.1"),))
    mass = sample_values(model, spec.parameters, 0, range(50))["load.mass"]
    first = int(np.argmax(mass <= 0))
    assert mass[first] <= 0
    with pytest.raises(ParameterError, match=f"sample {first} of the sweep.*load.mass must be "
                                             "> 0"):
        run_sweep(spec, inline=True)


def test_samples_come_from_the_run_index_only(model):
    dists = [parse_distribution("load.mass", "uniform:200:300"),
             parse_distribution("cylinder.leakage", "pct:20")]
    all_ = sample_values(model, dists, 3, range(10))
    some = sample_values(model, dists, 3, [7, 2])
    assert some["load.mass"].tolist() == [all_["load.mass"][7], all_["load.mass"][2]]
    rng = np.random.default_rng(np.random.SeedSequence(3, spawn_key=(7,)))
    assert all_["load.mass"][7] == rng.uniform(200, 300)
    nominal = model.cylinder.leakage
    assert np.all(np.abs(all_["cylinder.leakage"] / nominal - 1) <= 0.2)


def test_grid_axis_forms():
    assert parse_grid_axis("dvsmc.delta", "log:1e2:1e4:3").values == pytest.approx((1e2, 1e3,
                                                                                     1e4))
    assert parse_grid_axis("dvsmc.xi_max", [0.5, 1]).values == (0.5, 1.0)


# --------------------------------------------------------------------------- results


def test_batch_metrics_equal_the_per_run_path(model, inline_result):
    # Independent path: simulate() (its own prepare, assemble, SimResult.metrics) per run.
    # Tolerance 1e-12 relative: same formulas, summation order may differ by an ulp.
    res, spec = inline_result, _spec(model)
    plants = sample_models(model, spec.parameters, 3, spec.seed)
    for j, m in enumerate(plants):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", EndStopWarning)
            r = simulate(m, "dvsmc", 0.1 * model.cylinder.stroke, 0.5, spec.design,
                         controller_model=model)
        ref = r.metrics()
        for name in ("overshoot_m", "overshoot_pct", "settling_time_s",
                     "settling_time_first_entry_s", "rise_time_s", "steady_state_error_m",
                     "iae_m_s", "max_current_A", "max_voltage_V", "max_pressure_Pa"):
            got = res.metric(name, "step:0.1")[j]
            want = getattr(ref, name)
            assert got == pytest.approx(want, rel=1e-12, abs=1e-15), (j, name, got, want)
        for key in (d.key for d in spec.parameters):
            assert res.columns[key][j] == m.value(key)


def test_load_step_recovers_and_is_judged(model, inline_result):
    res = inline_result
    dev = res.metric("max_error_m", "load-step:0.1")
    assert np.all(dev > 0)  # the load step moves the piston off its hold position
    # recovery: settled back within 1 % of the stroke by the end, or never (inf)
    rec = res.metric("recovery_time_s", "load-step:0.1")
    final = res.metric("final_error_m", "load-step:0.1")
    assert np.array_equal(np.isinf(rec), final > 0.01 * model.cylinder.stroke)
    # the specs apply to the step scenario only (load-step has no overshoot metric)
    checks = res.spec_pass()
    assert set(checks) == {"no divergence", "within stroke", "overshoot_pct<=0.5",
                           "settling_time_s<=0.8"}
    y = res.yield_()
    assert y.passed == int(res.passed.sum()) and y.low <= y.estimate <= y.high


def test_any_chunking_gives_the_same_table(model, inline_result):
    _same(inline_result, run_sweep(_spec(model), inline=True, chunk_size=5))


def test_monte_carlo_on_a_local_cluster(model, inline_result, local_client, tmp_path):
    res = run_sweep(_spec(model), client=local_client, chunk_size=3, progress=False)
    assert res.workers == 2
    _same(res, inline_result)
    path = res.to_csv(tmp_path / "runs.csv")
    rows = path.read_text().splitlines()
    assert len(rows) == len(res) + 1 and rows[0].startswith("run,design,sample,load.mass")


def test_the_default_cluster_carries_its_config_to_the_worker_processes(local_client):
    import dask

    def config():
        return {k: dask.config.get(k) for k in CLUSTER_CONFIG}

    assert config() != CLUSTER_CONFIG  # this process keeps dask's defaults (no leak)
    seen = local_client.run(config)
    assert len(seen) == 2 and all(v == CLUSTER_CONFIG for v in seen.values())
    # and the workers act on it: no statistical profiler among their periodic callbacks
    callbacks = local_client.run(lambda dask_worker: sorted(dask_worker.periodic_callbacks))
    assert all("profile" not in names for names in callbacks.values()), callbacks
    # the nanny's pre-spawn environment reached the workers, though local_cluster put this
    # process's own environment back (the autouse global_state_unchanged guard checks that
    # in test_closing_its_own_cluster_stops_the_heartbeats_first, which starts its own)
    threads = local_client.run(lambda: os.environ.get("OMP_NUM_THREADS"))
    assert list(threads.values()) == ["1", "1"]
    assert os.environ.get("OMP_NUM_THREADS") != "1" or "OMP_NUM_THREADS" in _ENV_AT_IMPORT


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def scheduler_and_worker(tmp_path):
    """``dask scheduler`` and ``dask worker`` as separate processes on 127.0.0.1."""
    dask_cli = Path(sys.executable).with_name("dask")
    port = _free_port()
    addr = f"tcp://127.0.0.1:{port}"
    env = dict(os.environ)
    procs = [subprocess.Popen([str(dask_cli), "scheduler", "--host", "127.0.0.1", "--port",
                               str(port), "--dashboard-address", ":0", "--no-show"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env,
                              cwd=tmp_path)]
    try:
        procs.append(subprocess.Popen([str(dask_cli), "worker", addr, "--nthreads", "1",
                                       "--nworkers", "1", "--host", "127.0.0.1",
                                       "--no-dashboard"],
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                      env=env, cwd=tmp_path))
        from distributed import Client

        deadline = time.monotonic() + 60
        while True:
            try:
                with Client(addr, timeout=5) as c:
                    if c.scheduler_info()["workers"]:
                        break
            except OSError:
                pass
            if time.monotonic() > deadline:
                raise RuntimeError("dask scheduler/worker did not come up in 60 s")
            time.sleep(0.5)
        yield addr
    finally:
        for p in reversed(procs):  # the worker first, then the scheduler
            p.terminate()
            try:
                p.wait(timeout=5)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


#: Whether a worker's heartbeat runs (a lambda: cloudpickle sends it by value; the workers
#: cannot import this test module by name).
_heartbeat_running = lambda dask_worker: dask_worker.periodic_callbacks["heartbeat"].is_running()  # noqa: E731


def test_same_sweep_on_a_separate_scheduler_and_worker(model, inline_result,
                                                       scheduler_and_worker):
    from distributed import Client

    res = run_sweep(_spec(model), scheduler=scheduler_and_worker, chunk_size=4)
    assert res.workers == 1
    _same(res, inline_result)
    # a cluster that is not ours keeps its heartbeats (without them the scheduler would drop
    # its workers after distributed.scheduler.worker-ttl)
    with Client(scheduler_and_worker, timeout=10) as c:
        assert list(c.run(_heartbeat_running).values()) == [True]


def test_closing_its_own_cluster_stops_the_heartbeats_first(model, monkeypatch):
    """run_sweep stops the workers' heartbeats of the LocalCluster it started, while the
    scheduler still answers, then closes it: no heartbeat can start while the scheduler
    terminates, which distributed logs as an ERROR with a traceback (seen once on CI)."""
    from distributed import Client

    from eha_design.sweep import run as sweep_run

    with local_cluster(1) as cluster, Client(cluster) as client:
        assert list(client.run(_heartbeat_running).values()) == [True]
        sweep_run.stop_heartbeats(client)
        assert list(client.run(_heartbeat_running).values()) == [False]
        assert cluster.scheduler_info["workers"]  # the worker is still there, only quiet
    seen = []
    real = sweep_run.stop_heartbeats

    def recording(client):
        before = client.run(_heartbeat_running)
        real(client)
        seen.append((before, client.run(_heartbeat_running)))

    monkeypatch.setattr(sweep_run, "stop_heartbeats", recording)
    res = run_sweep(_spec(model, runs=2), n_workers=1)
    assert len(res) == 2
    assert [(list(b.values()), list(a.values())) for b, a in seen] == [([True], [False])]


def test_design_grid_with_heat_map(model, local_client, tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    from eha_design.sim import plots

    spec = SweepSpec(model, None, scenarios=(parse_scenario("step:0.3"),), duration=1.0,
                     grid=(parse_grid_axis("dvsmc.xi_max", "0.5,1"),
                           parse_grid_axis("dvsmc.delta", "log:1e2:1e4:3")),
                     specs=(parse_spec("overshoot_pct<=1"),))
    res = run_sweep(spec, client=local_client)
    assert len(res) == 6 and len(res.grid_points) == 6
    # each grid point equals simulate() with that design (independent path)
    for k in (0, 5):
        d = apply_grid_point(spec.design, res.grid_points[k])
        ref = simulate(model, "dvsmc", 0.3 * model.cylinder.stroke, 1.0, d).metrics()
        assert res.metric("settling_time_s")[k] == pytest.approx(ref.settling_time_s,
                                                                 rel=1e-12)
    fig = res.plot_heatmap("settling_time_s")
    texts = [t for t in fig.axes[0].texts]
    assert len(texts) == 6  # one annotated cell per grid point
    shown = sorted(float(t.get_text()) for t in texts)
    assert shown == pytest.approx(sorted(float(f"{v:.3g}") for v in
                                         res.design_values("settling_time_s")))
    plots.save(fig, tmp_path / "heat.png")
    assert (tmp_path / "heat.png").stat().st_size > 1000
    yields = res.design_yields()
    assert [y.runs for y in yields] == [1] * 6


def test_cli_sweep_writes_table_and_summary(model, tmp_path, capsys):
    import json

    from eha_design.cli import main

    code = main(["sweep", "wang2021", "--runs", "6", "--param", "load.mass=pct:10",
                 "--spec", "overshoot_pct<=1", "--duration", "0.3", "--workers", "1",
                 "--out", str(tmp_path), "--json"])
    assert code == 0
    out = json.loads(capsys.readouterr().out)
    assert out["runs"] == 6 and out["yield"]["method"] == "clopper-pearson"
    assert (tmp_path / "runs.csv").is_file() and (tmp_path / "summary.json").is_file()
    assert math.isclose(out["pass_rate_per_check"]["no divergence"], 1.0)


def test_sensor_noise_is_per_run_and_chunk_invariant(model):
    # noise only: each sample draws its own noise sequence from its index, so the runs differ
    # from one another and the table does not depend on the chunking
    spec = SweepSpec(model, None, runs=4, seed=3, noise_std=2e-5, duration=0.3,
                     scenarios=(parse_scenario("step:0.1"),))
    a = run_sweep(spec, inline=True, chunk_size=1)
    b = run_sweep(spec, inline=True)
    _same(a, b)
    iae = a.metric("iae_m_s")
    assert len(set(iae.tolist())) == 4
    with pytest.raises(ParameterError, match="every run would be the same"):
        SweepSpec(model, None, runs=4, scenarios=(parse_scenario("step:0.1"),))


def test_sweep_toml_section(model, tmp_path):
    from eha_design.sweep import load_sweep

    f = tmp_path / "sweep.toml"
    f.write_text('[sweep]\nruns = 5\nseed = 2\nscenarios = ["step:0.2", "sine:0.1:0.5"]\n'
                 'specs = ["overshoot_pct<=1"]\n[sweep.parameters]\n'
                 '"load.mass" = "pct:10"\n"cylinder.leakage" = {dist = "uniform", low = 1e-11,'
                 ' high = 3e-11}\n[sweep.grid]\n"dvsmc.xi_max" = [0.5, 1.0]\n')
    spec = SweepSpec(model, None, **load_sweep(f))
    assert spec.runs == 5 and spec.total_runs == 10
    assert [d.kind for d in spec.parameters] == ["pct", "uniform"]
    assert [s.kind for s in spec.scenarios] == ["step", "sine"]
    f.write_text("[sweep]\nrunz = 5\n")
    with pytest.raises(ParameterError, match="unknown key 'runz'"):
        load_sweep(f)
