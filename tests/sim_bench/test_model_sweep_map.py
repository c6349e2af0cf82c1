"""Sweeps with natural continuation and (T, D) maps through executors, dask included."""

from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from sim_bench.model import map as model_map
from sim_bench.model import steady_state, sweep
from sim_bench.params import Excitation, ModelParams

P = ModelParams()


def test_sweep_branches_match_pointwise_solutions():
    periods = np.linspace(24e-3, 27e-3, 13)
    r = sweep(P, periods, 0.8, 6.8e-3)
    assert r.parameter == "period" and r.fixed == {"duty": 0.8, "force": 6.8e-3}
    rest = r.branches["rest"]
    for i in (0, 6, 12):
        s = steady_state(P, Excitation(period=periods[i], duty=0.8, force=6.8e-3))
        assert rest.velocity[i] == pytest.approx(s.velocity, rel=1e-9, abs=1e-12)
    fwd, bwd = r.branches["forward"], r.branches["backward"]
    assert fwd.velocity[0] == pytest.approx(rest.velocity[0], rel=1e-9)
    assert bwd.velocity[-1] == pytest.approx(rest.velocity[-1], rel=1e-9)
    # coexisting orbits near T = 25-26 ms: the forward branch stays on the low-force orbit
    assert np.any(np.abs(fwd.max_force - bwd.max_force) > 10e-3)
    assert all(t.converged.all() for t in r.branches.values())


def test_sweep_over_duty_and_force():
    d = sweep(P, 30e-3, [0.3, 0.5, 0.7], 6.8e-3, branches=("rest",))
    assert d.parameter == "duty" and d.branches["rest"].velocity.shape == (3,)
    f = sweep(P, 30e-3, 0.5, np.array([5e-3, 6e-3]), branches=("forward",))
    assert f.parameter == "force" and set(f.branches) == {"forward"}


def test_sweep_refuses_ambiguous_input():
    with pytest.raises(ValueError, match="exactly one"):
        sweep(P, [0.03, 0.04], [0.5, 0.6], 6.8e-3)
    with pytest.raises(ValueError, match="branch"):
        sweep(P, [0.03], 0.5, 6.8e-3, branches=("sideways",))


def test_map_50_by_50_on_the_default_process_pool():
    periods = np.linspace(20e-3, 80e-3, 50)
    duties = np.linspace(0.1, 0.9, 50)
    m = model_map(P, periods, duties, 6.8e-3, workers=2)
    t = m.table
    assert t.velocity.shape == (50, 50)
    assert t.converged.mean() > 0.99
    # both sides of the grazing boundary appear, non-impacting at long duty and short period
    assert 0 < t.impacting.mean() < 1
    assert not t.impacting[-5, 5]
    s = steady_state(P, Excitation(period=periods[7], duty=duties[31], force=6.8e-3))
    assert t.velocity[31, 7] == pytest.approx(s.velocity, rel=1e-9, abs=1e-12)


def test_map_through_any_executor_and_a_dask_cluster():
    distributed = pytest.importorskip("dask.distributed")
    periods = np.array([26.839e-3, 32.4958e-3, 45e-3])
    duties = np.array([0.5, 0.8])
    with ThreadPoolExecutor(2) as pool:
        local = model_map(P, periods, duties, 6.8e-3, executor=pool)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False, dashboard_address=None) as cluster:
        with distributed.Client(cluster) as client:
            remote = model_map(P, periods, duties, 6.8e-3, executor=client.get_executor())
    np.testing.assert_allclose(remote.table.velocity, local.table.velocity, rtol=1e-12)
    assert remote.table.velocity[1, 0] == pytest.approx(5.00e-3, rel=1e-3)
