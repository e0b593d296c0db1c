"""The controller protocol: what the simulator calls at the control rate.

A controller is built once on the *nominal* parameters, the control period and its settings,
and returns one voltage per motor at every control step, held until the next. Batch form:
``reset_batch(nsim)``, then ``batch(BatchMeasurement, BatchReference)`` on (nsim, n) arrays;
scalar form: ``reset()`` and ``__call__(Measurement, ReferenceSample)``, which
:class:`BatchControllerBase` runs as the batch of one. :func:`as_batch_controller` turns any
scalar controller (even a bare function) into a batch one. More: docs/design.md, section 'The
controller protocol'.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from fjr_mj.errors import ParameterError

__all__ = [
    "cached_design",
    "Measurement",
    "ReferenceSample",
    "Controller",
    "BatchMeasurement",
    "BatchReference",
    "BatchController",
    "BatchControllerBase",
    "ScalarControllerAdapter",
    "as_batch_controller",
    "RowGroups",
]


@dataclass(frozen=True)
class Measurement:
    """Measured state at time t (what the paper assumes available: full state).

    Attributes:
        t: time, s.
        q, dq: link angles (rad, from hanging down) and rates (rad/s), shape (n,).
        theta, dtheta: motor angles (link side of the gearbox) and rates, shape (n,).
    """

    t: float
    q: np.ndarray
    dq: np.ndarray
    theta: np.ndarray
    dtheta: np.ndarray


@dataclass(frozen=True)
class ReferenceSample:
    """The reference at time t.

    Attributes:
        q: commanded link angles, rad, shape (n,).
        derivatives: shape (k, n): rows are q_ref', q_ref'', ... up to the order the reference
            provides (k may be 0; a step has k = 0 and all derivatives are zero).
    """

    q: np.ndarray
    derivatives: np.ndarray

    def derivative(self, order: int) -> np.ndarray:
        """q_ref^(order) (order ≥ 1), zeros beyond what the reference provides."""
        if order == 0:
            return self.q
        if order <= self.derivatives.shape[0]:
            return self.derivatives[order - 1]
        return np.zeros_like(self.q)


@runtime_checkable
class Controller(Protocol):
    """Called at the control rate; returns the voltages to hold over the next interval."""

    def reset(self) -> None:
        """Forget internal state (integrators, held voltages) before a new run."""
        ...

    def __call__(self, meas: Measurement, ref: ReferenceSample) -> np.ndarray:
        """Voltages, V, shape (n,), before the motor's saturation."""
        ...

    def info(self) -> dict[str, Any]:
        """JSON-ready settings and design data, written into the run's meta."""
        ...


@dataclass(frozen=True)
class BatchMeasurement:
    """Measured states of nsim simulations stepped in lock-step, at the common time t.

    Attributes:
        t: time, s (the same for every simulation).
        q, dq: link angles (rad, from hanging down) and rates (rad/s), shape (nsim, n).
        theta, dtheta: motor angles (link side of the gearbox) and rates, shape (nsim, n).

    The caller may reuse (overwrite) these arrays between control steps: a controller never
    keeps a reference to them.
    """

    t: float
    q: np.ndarray
    dq: np.ndarray
    theta: np.ndarray
    dtheta: np.ndarray

    def row(self, i: int) -> Measurement:
        """Simulation i's measurement (views of row i)."""
        return Measurement(self.t, self.q[i], self.dq[i], self.theta[i], self.dtheta[i])


@dataclass(frozen=True)
class BatchReference:
    """The references of nsim simulations at the common time t.

    Attributes:
        q: commanded link angles, rad, shape (nsim, n).
        derivatives: shape (nsim, k, n): per simulation the rows q_ref', q_ref'', ... (k may
            be 0; every simulation carries the same k, zeros where its reference has fewer).
    """

    q: np.ndarray
    derivatives: np.ndarray

    def derivative(self, order: int) -> np.ndarray:
        """q_ref^(order), (nsim, n) (order 0: q), zeros beyond what the reference provides."""
        if order == 0:
            return self.q
        if order <= self.derivatives.shape[1]:
            return self.derivatives[:, order - 1]
        return np.zeros_like(self.q)

    def row(self, i: int) -> ReferenceSample:
        """Simulation i's reference sample (views of row i)."""
        return ReferenceSample(self.q[i], self.derivatives[i])


@runtime_checkable
class BatchController(Protocol):
    """Evaluated once per control step for nsim simulations at once."""

    def reset_batch(self, nsim: int) -> None:
        """Per-simulation internal state (integrators, held voltages, ...) for nsim runs."""
        ...

    def batch(self, meas: BatchMeasurement, ref: BatchReference) -> np.ndarray:
        """Voltages, V, shape (nsim, n), before the motors' saturation."""
        ...

    def info(self) -> dict[str, Any]:
        """JSON-ready settings and design data, written into the run's meta."""
        ...


#: Set-point designs a controller keeps before its cache is cleared.
DESIGN_CACHE_SIZE = 256


def cached_design(cache: dict[Any, Any], key: Any, build: Any) -> Any:
    """``cache[key]``, built by ``build()`` on a miss; the cache is cleared when it holds more
    than :data:`DESIGN_CACHE_SIZE` designs (the set-point caches of ``lqr`` and ``pid``)."""
    hit = cache.get(key)
    if hit is None:
        hit = build()
        if len(cache) > DESIGN_CACHE_SIZE:
            cache.clear()
        cache[key] = hit
    return hit


def _check_nsim(nsim: Any) -> int:
    if isinstance(nsim, bool) or not isinstance(nsim, (int, np.integer)) or nsim < 1:
        raise ParameterError(f"reset_batch: expected a number of simulations >= 1, got {nsim!r}")
    return int(nsim)


class BatchControllerBase:
    """Base of the batch controllers here: the scalar protocol as the batch of one.

    A subclass sets ``self.n`` (joints) and implements :meth:`_reset_rows` (per-row state for
    ``self.nsim`` rows) and :meth:`_batch`; :meth:`reset_batch` and :meth:`batch` check the
    shapes and call them. ``reset()`` is ``reset_batch(1)`` and ``__call__`` wraps its (n,)
    arrays as (1, n) views and returns row 0 of the batch.
    """

    n: int
    nsim: int = 0
    _shape: tuple[int, int] = (0, 0)

    def reset_batch(self, nsim: int) -> None:
        """Forget internal state and size it for ``nsim`` simulations."""
        self.nsim = _check_nsim(nsim)
        self._shape = (self.nsim, self.n)
        self._reset_rows()

    def reset(self) -> None:
        """Forget internal state before a new single run (the batch of one)."""
        self.reset_batch(1)

    def batch(self, meas: BatchMeasurement, ref: BatchReference) -> np.ndarray:
        """Voltages, V, shape (nsim, n), before the motors' saturation.

        Raises:
            ParameterError: arrays whose shape is not (nsim, n) (nsim of the last
                :meth:`reset_batch`) or derivatives not (nsim, k, n).
        """
        shape = self._shape
        if (
            meas.q.shape != shape
            or meas.dq.shape != shape
            or meas.theta.shape != shape
            or meas.dtheta.shape != shape
            or ref.q.shape != shape
            or ref.derivatives.shape[::2] != shape
            or ref.derivatives.ndim != 3
        ):
            self._shape_error(meas, ref)
        return self._batch(meas, ref)

    def __call__(self, meas: Measurement, ref: ReferenceSample) -> np.ndarray:
        """Voltages, V, shape (n,), before the motor's saturation (the batch of one)."""
        if self.nsim != 1:
            raise ParameterError(
                f"controller: sized for a batch of {self.nsim} simulations by reset_batch; call "
                "reset() before a single run"
            )
        f = _as_float
        q, dq, th, dth = f(meas.q), f(meas.dq), f(meas.theta), f(meas.dtheta)
        rq, d = f(ref.q), f(ref.derivatives)
        one = BatchMeasurement(meas.t, q[None], dq[None], th[None], dth[None])
        one_ref = BatchReference(rq[None], d.reshape((1,) + d.shape))
        n = self.n
        shapes = (q.shape, dq.shape, th.shape, dth.shape, rq.shape)
        if shapes != ((n,),) * 5 or d.ndim != 2 or d.shape[1] != n:
            names = ("q", "dq", "theta", "dtheta", "ref.q")
            bad = [f"{k} {v}" for k, v in zip(names, shapes, strict=True) if v != (n,)]
            if d.ndim != 2 or d.shape[1] != n:
                bad.append(f"ref.derivatives {d.shape}")
            raise ParameterError(
                f"controller: expected arrays of shape (n,) = ({n},) (derivatives (k, n)) for "
                f"{n} joint(s), got {', '.join(bad)}"
            )
        return self._batch(one, one_ref)[0]

    def _shape_error(self, meas: BatchMeasurement, ref: BatchReference) -> None:
        nsim, n = self._shape
        got = {
            "q": meas.q.shape,
            "dq": meas.dq.shape,
            "theta": meas.theta.shape,
            "dtheta": meas.dtheta.shape,
            "ref.q": ref.q.shape,
        }
        bad = [f"{k} {v}" for k, v in got.items() if v != (nsim, n)]
        d = ref.derivatives.shape
        if len(d) != 3 or (d[0], d[2]) != (nsim, n):
            bad.append(f"ref.derivatives {d}")
        raise ParameterError(
            f"controller: expected arrays of shape (nsim, n) = ({nsim}, {n}) (derivatives "
            f"(nsim, k, n)) for {n} joint(s) and the {nsim} simulation(s) of the last "
            f"reset_batch, got {', '.join(bad)}"
        )

    # -- for subclasses ---------------------------------------------------------------------
    def _reset_rows(self) -> None:
        """Create the per-row state for ``self.nsim`` rows."""

    def _batch(self, meas: BatchMeasurement, ref: BatchReference) -> np.ndarray:
        raise NotImplementedError


class RowGroups:
    """Rows of a batch grouped by the design their set-point selects.

    Args:
        key_of: maps the set-points q_d (nsim, n) to design keys (nsim, n) (e.g. indices on a
            design grid, or q_d rounded); rows whose keys are equal share a design.

    Call :meth:`update` with the reference's q every control step. It costs one bytes
    comparison while q_d does not change, and groups anew only when the keys change: one
    group of all rows (``rows = slice(None)``, the common Monte Carlo case) when every row
    has the same key, else one per distinct key (``rows`` an index array).

    Attributes:
        groups: list of ``(row, rows)``: ``row`` the first row of the group (its q_d selects
            the design), ``rows`` the rows it serves.
        q_changed: whether the last :meth:`update` saw a new q_d (other rows' values may
            depend on q_d itself, not only on its key).
    """

    def __init__(self, key_of: Any) -> None:
        self._key_of = key_of
        self._q: bytes | None = None
        self._keys: np.ndarray | None = None
        self.groups: list[tuple[int, Any]] = []
        self.q_changed = False

    def update(self, q_d: np.ndarray) -> bool:
        """Take this step's set-points (nsim, n); True when the groups (or keys) changed."""
        b = q_d.tobytes()
        self.q_changed = b != self._q
        if not self.q_changed:
            return False
        self._q = b
        keys = self._key_of(q_d)
        old = self._keys
        if old is not None and old.shape == keys.shape and (old == keys).all():
            return False
        self._keys = keys
        if keys.shape[0] == 1 or (keys == keys[0]).all():
            self.groups = [(0, slice(None))]
        else:
            _, first, inverse = np.unique(keys, axis=0, return_index=True, return_inverse=True)
            inverse = inverse.reshape(-1)
            order = np.argsort(first)  # groups in the order of their first row
            self.groups = [(int(first[j]), np.flatnonzero(inverse == j)) for j in order]
        return True


_F64 = np.dtype(np.float64)


def _as_float(x: Any) -> np.ndarray:
    return x if type(x) is np.ndarray and x.dtype is _F64 else np.asarray(x, dtype=float)


class ScalarControllerAdapter:
    """A scalar controller run as a batch: one deep copy per simulation, called row by row.

    Args:
        controller: any object with ``__call__(Measurement, ReferenceSample) -> (n,)`` and
            optionally ``reset()`` and ``info()`` (a bare function ``(meas, ref) -> volts`` too).

    :meth:`reset_batch` deep-copies the prototype once per simulation (so internal state is
    per simulation; a batch of one uses the prototype itself) and calls each one's ``reset()``
    if it has one. :meth:`batch` hands each
    copy its row, as views of a private copy of the inputs (a controller that keeps a
    reference to its arrays keeps values that do not change under it).
    """

    def __init__(self, controller: Any) -> None:
        if not callable(controller):
            raise ParameterError(
                f"as_batch_controller: expected a controller (a callable (meas, ref) -> "
                f"volts), got {controller!r}"
            )
        self.controller = controller
        self.copies: list[Any] = []

    def reset_batch(self, nsim: int) -> None:
        nsim = _check_nsim(nsim)
        # a batch of one (a single run) drives the caller's own object, as a plain loop would
        if nsim == 1:
            self.copies = [self.controller]
        else:
            self.copies = [copy.deepcopy(self.controller) for _ in range(nsim)]
        for c in self.copies:
            reset = getattr(c, "reset", None)
            if callable(reset):
                reset()

    def batch(self, meas: BatchMeasurement, ref: BatchReference) -> np.ndarray:
        q = np.array(meas.q, dtype=float)
        nsim, n = q.shape
        if len(self.copies) != nsim:
            raise ParameterError(
                f"controller: got {nsim} simulations, sized for {len(self.copies)} by reset_batch"
            )
        m = BatchMeasurement(
            meas.t, q, np.array(meas.dq, dtype=float), np.array(meas.theta, dtype=float),
            np.array(meas.dtheta, dtype=float),
        )  # fmt: skip
        r = BatchReference(np.array(ref.q, dtype=float), np.array(ref.derivatives, dtype=float))
        out = np.empty((nsim, n))
        for i, c in enumerate(self.copies):
            u = np.asarray(c(m.row(i), r.row(i)), dtype=float)
            if u.shape != (n,):
                raise ParameterError(
                    f"controller output: expected {n} voltages for simulation {i}, got shape "
                    f"{u.shape}"
                )
            out[i] = u
        return out

    def info(self) -> dict[str, Any]:
        info = getattr(self.controller, "info", None)
        if callable(info):
            return dict(info())
        return {"type": getattr(self.controller, "__name__", type(self.controller).__name__)}


def as_batch_controller(controller: Any) -> Any:
    """A controller with ``reset_batch`` / ``batch`` / ``info``.

    Returns ``controller`` itself when it has ``batch`` and ``reset_batch`` (every controller
    of this package); otherwise a :class:`ScalarControllerAdapter` that keeps one deep copy of
    it per simulation and loops over the rows (correct for any scalar controller, but a Python
    call per simulation and step).

    Raises:
        ParameterError: ``controller`` is not callable.
    """
    if callable(getattr(controller, "batch", None)) and callable(
        getattr(controller, "reset_batch", None)
    ):
        return controller
    return ScalarControllerAdapter(controller)
