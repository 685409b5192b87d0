"""Particle swarm optimisation (dissertation section 2.5.2, eq. 34-36).

Each particle k of the swarm is a point X_k in the N-dimensional search box (eq. 34). Per
iteration i its velocity and position are updated (eq. 35, 36)::

    V_k(i+1) = w V_k(i) + c1 r1 (pbest_k - X_k(i)) + c2 r2 (gbest - X_k(i))
    X_k(i+1) = X_k(i) + V_k(i+1)

with inertia ``w``, cognitive constant ``c1``, social constant ``c2`` and r1, r2 drawn
uniformly in [0, 1) for every particle and every dimension. Velocities are clamped to the
width of the box per dimension; a particle that leaves the box is mirrored back inside and
the offending velocity component reversed ("bounced back into the searching area").

Built like scipy's ``differential_evolution``: `minimize_pso` only checks its arguments,
builds a `ParticleSwarmSolver` and calls `ParticleSwarmSolver.solve`. The solver holds an
immutable `SwarmState`; `ParticleSwarmSolver.step` makes the next one with the pure
functions below, so it can be driven one iteration at a time (a progress bar, a test).

Iterations and objective calls: iteration 1 evaluates the initial swarm; each later
iteration moves the swarm and evaluates it. The objective is called exactly once per
iteration with every position, ``objective(positions (n_particles, n_dims)) -> (n_particles,)``,
so ``nfev == nit * n_particles``. A non-finite cost counts as +inf.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any, Callable, Sequence

import numpy as np

from ._settings import CheckedSettings, setting

Objective = Callable[[np.ndarray], np.ndarray]

#: Dissertation settings (section 2.5.3: 20 particles, 200 iterations); the constants
#: are Clerc's constriction values (w = 0.7298, c1 = c2 = 1.4962), rounded.
DEFAULT_N_PARTICLES = 20
DEFAULT_MAX_ITER = 200
DEFAULT_W = 0.72
DEFAULT_C1 = 1.49
DEFAULT_C2 = 1.49
DEFAULT_STALL_ITERATIONS = 50
DEFAULT_TOL = 1e-10


@dataclass(frozen=True)
class SwarmSettings(CheckedSettings):
    """The swarm constants a stage passes to `minimize_pso` (eq. 34-36), checked when built.

    n_particles: swarm size M, >= 2 (20 in the dissertation).
    max_iter: iteration budget = objective calls, >= 1 (200 in the dissertation).
    w, c1, c2: inertia, cognitive and social constants of eq. 35, >= 0.
    stall_iterations, tol: stop once the best cost improved by at most ``tol`` (relative)
        for ``stall_iterations`` consecutive iterations.

    Shared by `StaticSettings` and `DynamicSettings` (config tables ``[static.swarm]``,
    ``[dynamic.swarm]``).
    """

    n_particles: int = setting(DEFAULT_N_PARTICLES, "int", minimum=2)
    max_iter: int = setting(DEFAULT_MAX_ITER, "int", minimum=1)
    w: float = setting(DEFAULT_W, "float", minimum=0.0)
    c1: float = setting(DEFAULT_C1, "float", minimum=0.0)
    c2: float = setting(DEFAULT_C2, "float", minimum=0.0)
    stall_iterations: int = setting(DEFAULT_STALL_ITERATIONS, "int", minimum=1)
    tol: float = setting(DEFAULT_TOL, "float", minimum=0.0)

    def kwargs(self) -> dict[str, Any]:
        """The keyword arguments of `minimize_pso` these settings fix."""
        return {"n_particles": self.n_particles, "max_iter": self.max_iter, "w": self.w, "c1": self.c1,
                "c2": self.c2, "stall_iterations": self.stall_iterations, "tol": self.tol}


@dataclass(frozen=True)
class PSOResult:
    """Outcome of a swarm run (style habit 2: one result object, scipy's field names).

    x: best position found, shape (n_dims,). fun: its cost. success: a finite cost was
    found and the run ended by stall or by the iteration budget (not by the callback).
    message: why it stopped. nfev: objective values computed (particles x calls).
    nit: iterations = objective calls. history: best cost after each iteration, (nit,).
    settings: the swarm constants and the seed information, for provenance (JSON-ready).
    """

    x: np.ndarray
    fun: float
    success: bool
    message: str
    nfev: int
    nit: int
    history: np.ndarray
    settings: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable summary (history as a list)."""
        return {"x": [float(v) for v in self.x], "fun": float(self.fun), "success": bool(self.success),
                "message": self.message, "nfev": int(self.nfev), "nit": int(self.nit),
                "history": [float(v) for v in self.history], "settings": dict(self.settings)}


@dataclass(frozen=True, eq=False)
class SwarmState:
    """The swarm after ``iteration`` iterations. Arrays are never modified in place.

    positions, velocities: (n_particles, n_dims). costs: (n_particles,) at ``positions``.
    best_positions / best_costs: each particle's personal best (pbest). global_position /
    global_cost: the swarm's best (gbest). stall: consecutive iterations whose best-cost
    improvement was below the relative tolerance. history: best cost per iteration.
    """

    positions: np.ndarray
    velocities: np.ndarray
    costs: np.ndarray
    best_positions: np.ndarray
    best_costs: np.ndarray
    global_position: np.ndarray
    global_cost: float
    iteration: int
    nfev: int
    stall: int
    history: tuple[float, ...]


# --- pure update functions -----------------------------------------------------------------

def clean_costs(costs: Any, n_particles: int) -> np.ndarray:
    """The objective's answer as a float array (n_particles,), non-finite values as +inf."""
    out = np.asarray(costs, dtype=float)
    if out.shape != (n_particles,):
        raise ValueError(f"objective must return one cost per particle, shape ({n_particles},); "
                         f"got shape {np.shape(costs)}")
    out = out.copy()
    out[~np.isfinite(out)] = np.inf
    return out


def update_velocities(velocities: np.ndarray, positions: np.ndarray, best_positions: np.ndarray,
                      global_position: np.ndarray, r1: np.ndarray, r2: np.ndarray, *, w: float,
                      c1: float, c2: float, max_velocity: np.ndarray) -> np.ndarray:
    """Eq. 35, then each component clamped to +-``max_velocity`` (the box width per dimension)."""
    new = (w * velocities + c1 * r1 * (best_positions - positions)
           + c2 * r2 * (global_position[None, :] - positions))
    return np.clip(new, -max_velocity, max_velocity)


def reflect(positions: np.ndarray, velocities: np.ndarray, low: np.ndarray,
            high: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mirror positions outside [low, high] back inside; reverse those velocity components.

    With |velocity| <= high - low (the clamp of `update_velocities`) one mirror suffices;
    the final clip only guards against round-off.
    """
    above = positions > high
    below = positions < low
    mirrored = np.where(above, 2.0 * high - positions, np.where(below, 2.0 * low - positions, positions))
    mirrored = np.clip(mirrored, low, high)
    flipped = np.where(above | below, -velocities, velocities)
    return mirrored, flipped


def update_bests(state: SwarmState, positions: np.ndarray, velocities: np.ndarray,
                 costs: np.ndarray, *, tol: float) -> SwarmState:
    """The state after evaluating ``positions``: personal and global bests, stall count, history."""
    improved = costs < state.best_costs
    best_costs = np.where(improved, costs, state.best_costs)
    best_positions = np.where(improved[:, None], positions, state.best_positions)
    k = int(np.argmin(best_costs))
    new_global = float(best_costs[k])
    old_global = state.global_cost
    if new_global < old_global:
        global_position = best_positions[k].copy()
    else:
        new_global, global_position = old_global, state.global_position
    stall = state.stall + 1 if _stalled(old_global, new_global, tol) else 0
    return replace(state, positions=positions, velocities=velocities, costs=costs,
                   best_positions=best_positions, best_costs=best_costs,
                   global_position=global_position, global_cost=new_global,
                   iteration=state.iteration + 1, nfev=state.nfev + costs.size, stall=stall,
                   history=state.history + (new_global,))


def _stalled(old: float, new: float, tol: float) -> bool:
    """True when ``new`` improves on ``old`` by at most ``tol`` relative to |old|."""
    if math.isinf(old) and math.isinf(new):
        return True
    if math.isinf(old):
        return False
    return (old - new) <= tol * abs(old)


# --- input checks (style habit 3) -------------------------------------------------------------

def check_bounds(bounds: Any) -> tuple[np.ndarray, np.ndarray]:
    """``bounds`` as (low, high) arrays; ValueError unless finite with low < high everywhere."""
    try:
        b = np.asarray(bounds, dtype=float)
    except (TypeError, ValueError):
        raise ValueError("bounds must be a sequence of (low, high) pairs of numbers") from None
    if b.ndim != 2 or b.shape[1] != 2 or b.shape[0] < 1:
        raise ValueError(f"bounds must be a sequence of (low, high) pairs, got shape {b.shape}")
    if not np.all(np.isfinite(b)):
        raise ValueError("bounds must be finite")
    bad = np.flatnonzero(~(b[:, 0] < b[:, 1]))
    if bad.size:
        i = int(bad[0])
        raise ValueError(f"bounds[{i}] must have low < high, got ({b[i, 0]}, {b[i, 1]})")
    return b[:, 0].copy(), b[:, 1].copy()


def as_generator(rng: Any) -> tuple[np.random.Generator, dict[str, Any]]:
    """A Generator from ``rng`` (a Generator or an int seed) and JSON-ready seed information."""
    if isinstance(rng, np.random.Generator):
        state = rng.bit_generator.state
        return rng, {"rng": type(rng.bit_generator).__name__, "rng_state_at_start": _jsonable(state)}
    if isinstance(rng, (int, np.integer)) and not isinstance(rng, bool):
        if rng < 0:
            raise ValueError(f"rng seed must be >= 0, got {rng}")
        return np.random.default_rng(int(rng)), {"rng": "PCG64", "seed": int(rng)}
    raise ValueError(f"rng must be a numpy Generator or a non-negative int seed, got {type(rng).__name__}")


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.integer):
        return int(obj)
    return obj


def _check_positive_int(name: str, value: Any, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def _check_finite(name: str, value: Any, *, minimum: float | None = None) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(v) or (minimum is not None and v < minimum):
        allowed = "finite" if minimum is None else f"finite and >= {minimum}"
        raise ValueError(f"{name} must be {allowed}, got {value!r}")
    return v


def check_swarm_settings(*, n_particles: Any, max_iter: Any, w: Any, c1: Any, c2: Any,
                         stall_iterations: Any, tol: Any) -> dict[str, Any]:
    """The swarm constants checked (ValueError naming the bad one) and converted."""
    return {"n_particles": _check_positive_int("n_particles", n_particles, 2),
            "max_iter": _check_positive_int("max_iter", max_iter, 1),
            "stall_iterations": _check_positive_int("stall_iterations", stall_iterations, 1),
            "w": _check_finite("w", w, minimum=0.0), "c1": _check_finite("c1", c1, minimum=0.0),
            "c2": _check_finite("c2", c2, minimum=0.0), "tol": _check_finite("tol", tol, minimum=0.0)}


# --- the solver -----------------------------------------------------------------------------

class ParticleSwarmSolver:
    """A steppable particle swarm over a box (eq. 34-36). See `minimize_pso` for the arguments.

    ``state`` is the current `SwarmState` (None before the first `step`). `step` runs one
    iteration (one objective call) and returns the new state; `stop_reason` is set once a
    stopping rule fired; `solve` steps until then and returns a `PSOResult`.
    """

    def __init__(self, objective: Objective, bounds: Sequence[tuple[float, float]], *,
                 rng: np.random.Generator | int, n_particles: int = DEFAULT_N_PARTICLES,
                 max_iter: int = DEFAULT_MAX_ITER, w: float = DEFAULT_W, c1: float = DEFAULT_C1,
                 c2: float = DEFAULT_C2, stall_iterations: int = DEFAULT_STALL_ITERATIONS,
                 tol: float = DEFAULT_TOL, init: np.ndarray | None = None,
                 callback: Callable[[SwarmState], Any] | None = None) -> None:
        if not callable(objective):
            raise ValueError("objective must be callable: objective(positions) -> costs")
        self.low, self.high = check_bounds(bounds)
        checked = check_swarm_settings(n_particles=n_particles, max_iter=max_iter, w=w, c1=c1, c2=c2,
                                       stall_iterations=stall_iterations, tol=tol)
        self.n_particles = checked["n_particles"]
        self.max_iter = checked["max_iter"]
        self.stall_iterations = checked["stall_iterations"]
        self.w, self.c1, self.c2, self.tol = checked["w"], checked["c1"], checked["c2"], checked["tol"]
        if callback is not None and not callable(callback):
            raise ValueError("callback must be callable or None")
        self.rng, seed_info = as_generator(rng)
        self.init = self._check_init(init)
        self.objective = objective
        self.callback = callback
        self.width = self.high - self.low
        self.state: SwarmState | None = None
        self.stop_reason: str | None = None
        self.settings = {"w": self.w, "c1": self.c1, "c2": self.c2, "n_particles": self.n_particles,
                         "max_iter": self.max_iter, "stall_iterations": self.stall_iterations,
                         "tol": self.tol, "n_dims": int(self.low.size),
                         "bounds": [[float(a), float(b)] for a, b in zip(self.low, self.high)],
                         "n_init_given": 0 if self.init is None else int(self.init.shape[0]),
                         **seed_info}

    @property
    def n_dims(self) -> int:
        """Dimensions of the search box."""
        return int(self.low.size)

    def _check_init(self, init: Any) -> np.ndarray | None:
        if init is None:
            return None
        a = np.asarray(init, dtype=float)
        if a.ndim == 1:
            a = a[None, :]
        if a.ndim != 2 or a.shape[1] != self.low.size or not 1 <= a.shape[0] <= self.n_particles:
            raise ValueError(f"init must have shape (k, {self.low.size}) with 1 <= k <= n_particles "
                             f"({self.n_particles}), got {np.shape(init)}")
        if not np.all(np.isfinite(a)) or np.any(a < self.low) or np.any(a > self.high):
            raise ValueError("init positions must be finite and inside bounds")
        return a.copy()

    def _evaluate(self, positions: np.ndarray) -> np.ndarray:
        return clean_costs(self.objective(positions.copy()), self.n_particles)

    def _initial_state(self) -> SwarmState:
        """Uniform positions in the box (``init`` rows first); velocities U(low - x, high - x)."""
        m, d = self.n_particles, self.n_dims
        positions = self.low + self.rng.random((m, d)) * self.width
        if self.init is not None:
            positions[: self.init.shape[0]] = self.init
        velocities = (self.low - positions) + self.rng.random((m, d)) * self.width
        costs = self._evaluate(positions)
        empty = SwarmState(positions=positions, velocities=velocities, costs=costs,
                           best_positions=positions, best_costs=np.full(m, np.inf),
                           global_position=positions[0].copy(), global_cost=math.inf,
                           iteration=0, nfev=0, stall=0, history=())
        state = update_bests(empty, positions, velocities, costs, tol=self.tol)
        return replace(state, stall=0)

    def _next_state(self, state: SwarmState) -> SwarmState:
        m, d = self.n_particles, self.n_dims
        r1 = self.rng.random((m, d))
        r2 = self.rng.random((m, d))
        velocities = update_velocities(state.velocities, state.positions, state.best_positions,
                                       state.global_position, r1, r2, w=self.w, c1=self.c1,
                                       c2=self.c2, max_velocity=self.width)
        positions, velocities = reflect(state.positions + velocities, velocities, self.low, self.high)
        costs = self._evaluate(positions)
        return update_bests(state, positions, velocities, costs, tol=self.tol)

    def step(self) -> SwarmState:
        """One iteration (one objective call); sets `stop_reason` when a stopping rule fires."""
        if self.stop_reason is not None:
            raise RuntimeError(f"the swarm has stopped ({self.stop_reason}); build a new solver")
        self.state = self._initial_state() if self.state is None else self._next_state(self.state)
        s = self.state
        if self.callback is not None and self.callback(s):
            self.stop_reason = "callback"
        elif s.stall >= self.stall_iterations:
            self.stop_reason = "stall"
        elif s.iteration >= self.max_iter:
            self.stop_reason = "max_iter"
        return s

    def solve(self) -> PSOResult:
        """Step until a stopping rule fires; the result of the whole run."""
        while self.stop_reason is None:
            self.step()
        return self.result()

    def result(self) -> PSOResult:
        """The `PSOResult` of the iterations run so far."""
        s = self.state
        if s is None:
            raise RuntimeError("no iteration has run yet")
        messages = {
            "stall": (f"best cost improved by at most {self.tol:g} (relative) for "
                      f"{self.stall_iterations} iterations"),
            "max_iter": f"maximum number of iterations ({self.max_iter}) reached",
            "callback": "callback requested stop",
            None: "not finished",
        }
        message = messages[self.stop_reason]
        finite = math.isfinite(s.global_cost)
        if not finite:
            message += "; no particle had a finite cost"
        return PSOResult(x=s.global_position.copy(), fun=float(s.global_cost),
                         success=bool(finite and self.stop_reason in ("stall", "max_iter")),
                         message=message, nfev=int(s.nfev), nit=int(s.iteration),
                         history=np.asarray(s.history, dtype=float), settings=dict(self.settings))


def minimize_pso(objective: Objective, bounds: Sequence[tuple[float, float]], *,
                 n_particles: int = DEFAULT_N_PARTICLES, max_iter: int = DEFAULT_MAX_ITER,
                 w: float = DEFAULT_W, c1: float = DEFAULT_C1, c2: float = DEFAULT_C2,
                 rng: np.random.Generator | int, stall_iterations: int = DEFAULT_STALL_ITERATIONS,
                 tol: float = DEFAULT_TOL, init: np.ndarray | None = None,
                 callback: Callable[[SwarmState], Any] | None = None) -> PSOResult:
    """Minimise ``objective`` over the box ``bounds`` with a particle swarm (eq. 34-36).

    Parameters
    ----------
    objective
        ``objective(positions) -> costs``: positions (n_particles, n_dims), costs
        (n_particles,). Called once per iteration with the whole swarm (evaluate it in
        parallel if you like). Non-finite costs count as +inf.
    bounds
        Sequence of (low, high) per dimension, finite, low < high. Positions never leave it.
    n_particles
        Swarm size M, >= 2 (20 in the dissertation).
    max_iter
        Iteration budget = objective calls, >= 1 (200 in the dissertation).
    w, c1, c2
        Inertia, cognitive and social constants of eq. 35, >= 0.
    rng
        A ``numpy.random.Generator`` (used, and advanced, as is) or an int seed for
        ``np.random.default_rng``. The same seed gives the identical result.
    stall_iterations, tol
        Stop once the best cost improved by at most ``tol * |best|`` for
        ``stall_iterations`` consecutive iterations.
    init
        Optional starting positions (k, n_dims), 1 <= k <= n_particles, inside ``bounds``;
        they replace the first k random particles.
    callback
        ``callback(state: SwarmState)`` after each iteration; a truthy return stops the run.

    Returns
    -------
    PSOResult
    """
    return ParticleSwarmSolver(objective, bounds, rng=rng, n_particles=n_particles, max_iter=max_iter,
                               w=w, c1=c1, c2=c2, stall_iterations=stall_iterations, tol=tol,
                               init=init, callback=callback).solve()
