"""Particle swarm (mill_ident.identify.pso, dissertation eq. 34-36)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scipy.optimize import differential_evolution

from mill_ident.errors import StageError
from mill_ident.identify.pso import (ParticleSwarmSolver, PSOResult, SwarmSettings, SwarmState, minimize_pso,
                                     reflect, update_velocities)


def sphere(X):
    return np.sum((X - 0.3) ** 2, axis=1)


def rosenbrock(X):
    return np.sum(100.0 * (X[:, 1:] - X[:, :-1] ** 2) ** 2 + (1.0 - X[:, :-1]) ** 2, axis=1)


def rastrigin(X):
    return 10.0 * X.shape[1] + np.sum(X ** 2 - 10.0 * np.cos(2 * np.pi * X), axis=1)


class CountingObjective:
    def __init__(self, fn):
        self.fn = fn
        self.calls = 0
        self.shapes = []

    def __call__(self, X):
        self.calls += 1
        self.shapes.append(X.shape)
        return self.fn(X)


# --- reaching known optima -----------------------------------------------------------------

@pytest.mark.parametrize("n_dims", [2, 5])
def test_sphere_reaches_optimum(n_dims):
    res = minimize_pso(sphere, [(-5.0, 5.0)] * n_dims, rng=1, max_iter=400)
    assert isinstance(res, PSOResult)
    assert res.success
    np.testing.assert_allclose(res.x, 0.3, atol=1e-5)
    assert res.fun < 1e-10


@pytest.mark.parametrize("n_dims, atol", [(2, 1e-4), (3, 1e-2)])
def test_rosenbrock_reaches_optimum(n_dims, atol):
    for seed in range(3):
        res = minimize_pso(rosenbrock, [(-5.0, 5.0)] * n_dims, rng=seed, n_particles=30,
                           max_iter=1000, stall_iterations=200, tol=0.0)
        np.testing.assert_allclose(res.x, 1.0, atol=atol)
        assert res.fun < 1e-4


@pytest.mark.parametrize("n_dims", [2, 3])
def test_rastrigin_finds_global_minimum(n_dims):
    # Many local minima (spacing 1, each with cost >= 1): reaching cost < 1e-8 means the global one.
    for seed in range(3):
        res = minimize_pso(rastrigin, [(-5.12, 5.12)] * n_dims, rng=seed, n_particles=40,
                           max_iter=1000, stall_iterations=200)
        assert res.fun < 1e-8
        np.testing.assert_allclose(res.x, 0.0, atol=1e-5)


def test_matches_differential_evolution_on_rosenbrock():
    bounds = [(-3.0, 3.0)] * 3
    de = differential_evolution(lambda x: rosenbrock(x[None, :])[0], bounds, rng=0, tol=1e-12,
                                maxiter=2000, polish=False)
    pso = minimize_pso(rosenbrock, bounds, rng=0, n_particles=30, max_iter=1000,
                       stall_iterations=200, tol=0.0)
    np.testing.assert_allclose(de.x, 1.0, atol=1e-2)
    np.testing.assert_allclose(pso.x, 1.0, atol=1e-2)
    np.testing.assert_allclose(pso.x, de.x, atol=2e-2)
    assert pso.fun < 1e-4 and de.fun < 1e-4


# --- bounds, determinism, bookkeeping --------------------------------------------------------

@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2 ** 31 - 1),
       lows=st.lists(st.floats(-1e3, 1e3, allow_nan=False), min_size=1, max_size=4),
       widths=st.lists(st.floats(1e-3, 1e3, allow_nan=False), min_size=4, max_size=4),
       target=st.floats(-2e3, 2e3, allow_nan=False))
def test_positions_never_leave_bounds(seed, lows, widths, target):
    low = np.array(lows)
    high = low + np.array(widths[: low.size])
    seen = []

    def objective(X):
        seen.append(X.copy())
        return np.sum((X - target) ** 2, axis=1)  # optimum often outside the box: pushes on the walls

    res = minimize_pso(objective, list(zip(low, high)), rng=seed, n_particles=8, max_iter=30)
    allX = np.concatenate(seen)
    assert np.all(allX >= low) and np.all(allX <= high)
    assert np.all(res.x >= low) and np.all(res.x <= high)
    # the reported best is the best of every evaluated position
    all_costs = np.sum((allX - target) ** 2, axis=1)
    assert res.fun == all_costs.min()
    np.testing.assert_array_equal(res.x, allX[np.argmin(all_costs)])


def test_reflect_mirrors_and_reverses():
    low, high = np.array([0.0, 0.0]), np.array([1.0, 2.0])
    pos = np.array([[1.25, -0.5], [0.5, 1.0]])
    vel = np.array([[0.5, -1.0], [0.1, 0.2]])
    p, v = reflect(pos, vel, low, high)
    np.testing.assert_allclose(p, [[0.75, 0.5], [0.5, 1.0]])
    np.testing.assert_allclose(v, [[-0.5, 1.0], [0.1, 0.2]])


def test_velocity_update_is_eq35_and_clamped():
    x = np.array([[0.0, 0.0]])
    v = np.array([[1.0, -1.0]])
    pbest = np.array([[1.0, 1.0]])
    gbest = np.array([2.0, -2.0])
    r1 = np.array([[0.5, 0.5]])
    r2 = np.array([[0.25, 1.0]])
    new = update_velocities(v, x, pbest, gbest, r1, r2, w=0.5, c1=1.0, c2=2.0,
                            max_velocity=np.array([10.0, 3.0]))
    # 0.5*1 + 1*0.5*1 + 2*0.25*2 = 2;  0.5*-1 + 1*0.5*1 + 2*1*-2 = -4 -> clamped to -3
    np.testing.assert_allclose(new, [[2.0, -3.0]])


def test_same_seed_identical_result_and_generator_accepted():
    a = minimize_pso(rastrigin, [(-5.12, 5.12)] * 3, rng=42, max_iter=60)
    b = minimize_pso(rastrigin, [(-5.12, 5.12)] * 3, rng=np.random.default_rng(42), max_iter=60)
    c = minimize_pso(rastrigin, [(-5.12, 5.12)] * 3, rng=43, max_iter=60)
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.history, b.history)
    assert a.fun == b.fun and a.nfev == b.nfev
    assert not np.array_equal(a.history, c.history)
    assert a.settings["seed"] == 42 and a.settings["w"] == 0.72 and a.settings["n_particles"] == 20
    assert b.settings["rng"] == "PCG64" and "rng_state_at_start" in b.settings


def test_one_call_per_iteration_with_whole_swarm():
    obj = CountingObjective(sphere)
    res = minimize_pso(obj, [(-1.0, 1.0)] * 3, rng=0, n_particles=7, max_iter=25, stall_iterations=1000)
    assert obj.calls == res.nit == 25
    assert res.nfev == 25 * 7
    assert set(obj.shapes) == {(7, 3)}
    assert res.history.shape == (25,)
    assert np.all(np.diff(res.history) <= 0)  # the best never gets worse
    assert res.history[-1] == res.fun
    assert "maximum number of iterations" in res.message and res.success


def test_stall_stop():
    # a constant objective never improves: stops after exactly 1 + stall_iterations calls
    obj = CountingObjective(lambda X: np.ones(X.shape[0]))
    res = minimize_pso(obj, [(0.0, 1.0)] * 2, rng=0, max_iter=500, stall_iterations=12)
    assert res.nit == 13 and obj.calls == 13
    assert res.success and "12 iterations" in res.message


def test_callback_stops_early_and_sees_state():
    states = []

    def cb(state):
        assert isinstance(state, SwarmState)
        states.append(state.iteration)
        return state.iteration >= 5

    res = minimize_pso(sphere, [(-1.0, 1.0)] * 2, rng=0, max_iter=100, callback=cb)
    assert res.nit == 5 and states == [1, 2, 3, 4, 5]
    assert not res.success and "callback" in res.message


def test_non_finite_costs_count_as_inf():
    def objective(X):
        c = np.sum(X ** 2, axis=1)
        return np.where(X[:, 0] < 0.0, np.nan, c)  # half the box is "failed simulation"

    res = minimize_pso(objective, [(-1.0, 1.0)] * 2, rng=3, max_iter=150)
    assert np.isfinite(res.fun) and res.x[0] >= 0.0
    assert res.fun < 1e-6

    all_bad = minimize_pso(lambda X: np.full(X.shape[0], np.inf), [(0.0, 1.0)], rng=0, max_iter=5)
    assert not all_bad.success and all_bad.fun == np.inf and "no particle" in all_bad.message


def test_init_positions_are_used():
    seen = []

    def objective(X):
        seen.append(X.copy())
        return sphere(X)

    init = np.array([[0.3, 0.3]])
    res = minimize_pso(objective, [(-5.0, 5.0)] * 2, rng=0, max_iter=1, init=init)
    np.testing.assert_array_equal(seen[0][0], [0.3, 0.3])
    assert res.fun == 0.0 and res.nit == 1


def test_solver_is_steppable():
    solver = ParticleSwarmSolver(sphere, [(-2.0, 2.0)] * 2, rng=5, max_iter=10)
    first = solver.step()
    second = solver.step()
    assert (first.iteration, second.iteration) == (1, 2)
    assert second.global_cost <= first.global_cost
    assert first.positions is not second.positions  # states are not mutated in place
    res = solver.solve()
    assert res.nit == 10
    assert res.x.shape == (2,)
    with pytest.raises(RuntimeError):
        solver.step()
    direct = minimize_pso(sphere, [(-2.0, 2.0)] * 2, rng=5, max_iter=10)
    np.testing.assert_array_equal(direct.history, res.history)


@pytest.mark.parametrize("kwargs, word", [
    (dict(bounds=[(1.0, 0.0)]), "bounds[0]"),
    (dict(bounds=[(0.0, np.inf)]), "bounds"),
    (dict(bounds=[]), "bounds"),
    (dict(bounds=[(0.0, 1.0, 2.0)]), "bounds"),
    (dict(n_particles=1), "n_particles"),
    (dict(max_iter=0), "max_iter"),
    (dict(stall_iterations=0), "stall_iterations"),
    (dict(w=np.nan), "w"),
    (dict(c1=-1.0), "c1"),
    (dict(c2="a"), "c2"),
    (dict(tol=-1.0), "tol"),
    (dict(rng=None), "rng"),
    (dict(rng=-3), "rng"),
    (dict(init=np.array([[2.0]])), "init"),
    (dict(init=np.zeros((3, 2))), "init"),
    (dict(callback=3), "callback"),
])
def test_bad_arguments_raise_value_error_naming_them(kwargs, word):
    args = dict(bounds=[(0.0, 1.0)], rng=0)
    args.update(kwargs)
    bounds = args.pop("bounds")
    with pytest.raises(ValueError, match=word.replace("[", r"\[").replace("]", r"\]")):
        minimize_pso(sphere, bounds, **args)


def test_wrong_objective_shape_raises():
    with pytest.raises(ValueError, match="one cost per particle"):
        minimize_pso(lambda X: np.zeros(3), [(0.0, 1.0)], rng=0, n_particles=5)


def test_result_to_dict_is_json_ready():
    import json
    res = minimize_pso(sphere, [(-1.0, 1.0)] * 2, rng=np.random.default_rng(1), max_iter=3)
    text = json.dumps(res.to_dict())
    assert json.loads(text)["nit"] == 3


# --- the shared settings block of the swarm stages ------------------------------------------------

def test_swarm_settings_defaults_are_the_solvers_and_drive_it():
    """SwarmSettings() gives the dissertation's swarm; its kwargs() reproduce a direct call exactly."""
    swarm = SwarmSettings()
    assert (swarm.n_particles, swarm.max_iter, swarm.w, swarm.c1, swarm.c2, swarm.stall_iterations,
            swarm.tol) == (20, 200, 0.72, 1.49, 1.49, 50, 1e-10)
    default = minimize_pso(rastrigin, [(-5.12, 5.12)] * 2, rng=4, max_iter=30)
    via = minimize_pso(rastrigin, [(-5.12, 5.12)] * 2, rng=4, **SwarmSettings(max_iter=30).kwargs())
    np.testing.assert_array_equal(via.history, default.history)
    assert via.settings == default.settings
    small = minimize_pso(sphere, [(-1.0, 1.0)] * 2, rng=0, **SwarmSettings(n_particles=5, max_iter=4).kwargs())
    assert (small.nit, small.nfev) == (4, 20)


@pytest.mark.parametrize("changes, message", [
    (dict(n_particles=0), "SwarmSettings: n_particles must be >= 2, got 0"),
    (dict(n_particles=True), "SwarmSettings: n_particles must be an integer, got True"),
    (dict(max_iter=0), "SwarmSettings: max_iter must be >= 1, got 0"),
    (dict(stall_iterations=0), "SwarmSettings: stall_iterations must be >= 1, got 0"),
    (dict(w=float("inf")), "SwarmSettings: w must be a finite number"),
    (dict(c1=-1.0), "SwarmSettings: c1 must be >= 0"),
    (dict(c2="1"), "SwarmSettings: c2 must be a finite number"),
    (dict(tol=-1e-3), "SwarmSettings: tol must be >= 0"),
])
def test_swarm_settings_are_checked_when_built(changes, message):
    with pytest.raises(StageError, match=message):
        SwarmSettings(**changes)
