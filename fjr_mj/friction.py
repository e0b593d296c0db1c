"""Feeny–Moon motor-side friction (paper eq. 9) and its MuJoCo passive-force callback.

    f2(v) = fc (mu_k + (1 - mu_k) sech(beta v)) tanh(alpha v)

The paper's ``cosh^-1`` is 1/cosh (sech), not arccosh (undefined below 1). f2 is smooth and
odd, f2(0) = 0, it peaks near fc at small |v| (when beta ≪ alpha) and tends to mu_k fc.

MuJoCo has no native Feeny–Moon friction, so :func:`friction_callback` adds -f2(θ'_i) to
``qfrc_passive`` of every motor dof through ``mujoco.mjcb_passive``. That hook is one global per
process and is called once per integrator stage (4x per RK4 step) holding the GIL, so:

- one dispatcher is installed for the whole process; it looks the model up by the wrapper the
  binding hands back (``id``; the same MjModel object) or else by its ``mjModel`` pointer
  (``MjModel._address``), so several models in one process each get their own friction;
- while exactly one registration is open (the usual case: one ``Simulator.run``) that
  registration's own hook is installed instead of the dispatcher: it serves its model (and the
  MjData it was given) inline and hands every other call to the dispatcher, so the behaviour is
  the same, one Python frame and two dict lookups cheaper per call;
- it is installed only inside the :func:`friction_callback` context (try/finally; nested and
  re-entrant use is fine) and the previous hook is restored when the outermost context exits;
- the per-call work is a few float operations on precomputed dof addresses and memoryviews
  (measured on the single link: ~1.1 µs a call, of which ~0.7 µs is the binding's Python
  trampoline, i.e. what a hook that does nothing costs).

Native hook. When the optional C extension ``fjr_mj._friction_native`` was built (``pip install``
compiles it against the MuJoCo wheel's headers; without a compiler the build skips it) and no
foreign mjcb_passive is installed when the outermost context opens, the C function
``fjr_passive`` goes in instead (through a ctypes function pointer): a table keyed by the
``mjModel`` pointer holds the top registration of every open model, so the Python bookkeeping
above (stacks, nesting, restore) is unchanged and only the per-call work moves to C, same
formula in the same operation order. ``FJR_MJ_PYTHON_FRICTION=1`` in the environment forces the
Python hook (read when the outermost context opens). :func:`active_hook` says which one is in.

The forces are explicit in every integrator (MuJoCo does not differentiate a callback), so a
steep tanh(alpha v) bounds the timestep: alpha fc / J must stay well below 1 / timestep.
"""

from __future__ import annotations

import ctypes
import math
import os
import threading
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

if TYPE_CHECKING:  # the pure functions (feeny_moon) must not pull in MuJoCo
    import mujoco

from fjr_mj.errors import ParameterError
from fjr_mj.params import FrictionParams

__all__ = [
    "feeny_moon",
    "feeny_moon_derivative",
    "friction_callback",
    "installed_models",
    "hook_suspended",
    "active_hook",
    "native_available",
]

try:  # optional C extension (setup.py builds it when a compiler is there)
    from fjr_mj import _friction_native as _native
except ImportError:  # pragma: no cover - depends on the build
    _native = None

_PASSIVE_FN = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_void_p)
# The ctypes pointer to the C callback, created once and kept alive for the process (MuJoCo
# holds the raw address while it is installed).
_NATIVE_HOOK: Any = _PASSIVE_FN(_native.callback_address) if _native is not None else None


def native_available() -> bool:
    """Whether the native friction hook was built, against the headers of the MuJoCo version now
    running, and is not disabled by ``FJR_MJ_PYTHON_FRICTION=1``."""
    if _native is None or os.environ.get("FJR_MJ_PYTHON_FRICTION", "") not in ("", "0"):
        return False
    import mujoco

    # Built against other headers than the MuJoCo now running: mjData's layout may differ.
    return int(_native.HEADER_VERSION) == int(mujoco.mj_version())


def _sech(x: np.ndarray) -> np.ndarray:
    # 2 e^{-|x|} / (1 + e^{-2|x|}): no overflow for large |x| (cosh would overflow past ~710).
    e = np.exp(-np.abs(x))
    return 2.0 * e / (1.0 + e * e)


def feeny_moon(
    v: ArrayLike, *, coulomb: ArrayLike, mu_k: ArrayLike, alpha: ArrayLike, beta: ArrayLike
) -> np.ndarray:
    """Feeny–Moon friction torque f2(v) (paper eq. 9, sech for the paper's cosh⁻¹).

    Args:
        v: motor speed θ', rad/s (any shape; the parameters broadcast against it).
        coulomb: fc, N m. mu_k: kinetic/static ratio in [0, 1]. alpha: tanh steepness, s/rad.
        beta: Stribeck decay rate, s/rad.

    Returns:
        f2(v) = fc (mu_k + (1 - mu_k) sech(beta v)) tanh(alpha v), N m, same shape as the
        broadcast of the inputs. The plant feels -f2(θ').
    """
    v = np.asarray(v, dtype=float)
    fc, mk, a, b = (np.asarray(x, dtype=float) for x in (coulomb, mu_k, alpha, beta))
    return fc * (mk + (1.0 - mk) * _sech(b * v)) * np.tanh(a * v)


def feeny_moon_derivative(
    v: ArrayLike, *, coulomb: ArrayLike, mu_k: ArrayLike, alpha: ArrayLike, beta: ArrayLike
) -> np.ndarray:
    """df2/dv, N m s/rad (same arguments as :func:`feeny_moon`).

    d/dv [fc s(v) tanh(alpha v)] with s = mu_k + (1 - mu_k) sech(beta v):
    fc [-(1 - mu_k) beta sech(beta v) tanh(beta v) tanh(alpha v) + s alpha sech²(alpha v)].
    At v = 0 it is fc alpha (the slope that bounds an explicit integrator's timestep).
    """
    v = np.asarray(v, dtype=float)
    fc, mk, a, b = (np.asarray(x, dtype=float) for x in (coulomb, mu_k, alpha, beta))
    sb = _sech(b * v)
    sa = _sech(a * v)
    s = mk + (1.0 - mk) * sb
    return fc * (-(1.0 - mk) * b * sb * np.tanh(b * v) * np.tanh(a * v) + s * a * sa * sa)


class _Entry:
    """Friction of one model: precomputed dof addresses and parameters, a cheap ``apply`` and
    ``hook``, a stand-alone mjcb_passive for when this is the only registration."""

    __slots__ = ("apply", "data", "hook", "rows")

    def __init__(
        self,
        dofs: Sequence[int],
        frictions: Sequence[FrictionParams],
        model: Any,
        data: Any | None,
    ) -> None:
        self.data = data
        rows = tuple(
            (int(d), float(f.coulomb), float(f.mu_k), float(f.alpha), float(f.beta))
            for d, f in zip(dofs, frictions, strict=True)
        )
        self.rows = rows
        exp, tanh = math.exp, math.tanh
        hook: Callable[[Any, Any], None] | None = None
        # Memoryviews of the MjData we were given (its arrays are stable for its lifetime):
        # indexing one reads/writes a Python float, several times cheaper than numpy's
        # item()/__setitem__, and it saves two wrapper creations per call. Other MjData of the
        # same model take the general path.
        cached = (
            (memoryview(data.qvel), memoryview(data.qfrc_passive)) if data is not None else None
        )

        # Scalar math beats numpy for 1..7 dofs (no temporaries); this runs 4x per RK4 step.
        # sech(x) = 2 e^{-|x|} / (1 + e^{-2|x|}) cannot overflow.
        if len(rows) == 1:
            ((dof, fc, mk, a, b),) = rows
            two_one_minus = (1.0 - mk) * 2.0  # exact (x2), same bits as (1 - mk) * 2 * e

            def apply(d: Any) -> None:
                qvel, qfrc = (
                    cached if (cached is not None and d is data) else (d.qvel, d.qfrc_passive)
                )
                v = float(qvel[dof])
                e = exp(-abs(b * v))
                f2 = fc * (mk + two_one_minus * e / (1.0 + e * e)) * tanh(a * v)
                qfrc[dof] = float(qfrc[dof]) - f2

            if cached is not None:
                vel, frc = cached

                # The common case (Simulator.run: one model, one MjData) inlined into the hook
                # itself: no dispatcher frame, no dict lookups, no apply() call.
                def hook(m: Any, d: Any) -> None:
                    if m is model and d is data:
                        v = vel[dof]
                        e = exp(-abs(b * v))
                        frc[dof] -= fc * (mk + two_one_minus * e / (1.0 + e * e)) * tanh(a * v)
                    else:
                        _dispatch(m, d)

        else:

            def apply(d: Any) -> None:
                qvel, qfrc = (
                    cached if (cached is not None and d is data) else (d.qvel, d.qfrc_passive)
                )
                for dof, fc, mk, a, b in rows:
                    v = float(qvel[dof])
                    e = exp(-abs(b * v))
                    f2 = fc * (mk + (1.0 - mk) * 2.0 * e / (1.0 + e * e)) * tanh(a * v)
                    qfrc[dof] = float(qfrc[dof]) - f2

        self.apply = apply
        if hook is None:

            def hook(m: Any, d: Any) -> None:
                # Our model: straight to apply; anything else: the general dispatcher.
                if m is model:
                    apply(d)
                else:
                    _dispatch(m, d)

        self.hook = hook


# Process-wide state of the one mjcb_passive dispatcher. Registrations are stacks (re-entrant
# use) keyed by the Python wrapper's id (the binding passes the same MjModel object back: fast
# path) and by the model pointer ``_address`` (any other wrapper of the same mjModel).
_LOCK = threading.RLock()
_BY_ID: dict[int, list[_Entry]] = {}
_BY_ADDR: dict[int, list[_Entry]] = {}
_DEPTH = 0
_PREVIOUS: Callable[[Any, Any], None] | None = None
# True while the outermost context runs on the native hook (decided when it opens).
_NATIVE_ON = False


def _model_address(model: Any) -> int:
    return int(getattr(model, "_address", id(model)))


def _dispatch(model: Any, data: Any) -> None:
    stack = _BY_ID.get(id(model)) or _BY_ADDR.get(_model_address(model))
    if stack:
        stack[-1].apply(data)
    elif _PREVIOUS is not None:
        # A model we do not know: leave it to whatever hook was there before us.
        _PREVIOUS(model, data)


def _install_hook() -> None:
    """Set mjcb_passive for the current registrations (caller holds _LOCK, _DEPTH > 0).

    With exactly one registration (one model, not re-entered) its own ``hook`` goes in: it
    handles its model inline and hands everything else to :func:`_dispatch`, so behaviour is the
    same as the dispatcher's, one Python frame and two dict lookups cheaper per call.
    """
    import mujoco

    if _NATIVE_ON:
        if mujoco.get_mjcb_passive() is not _NATIVE_HOOK:
            mujoco.set_mjcb_passive(_NATIVE_HOOK)
        return
    stacks = [v for v in _BY_ID.values() if v]
    only = stacks[0] if len(stacks) == 1 and len(stacks[0]) == 1 else None
    mujoco.set_mjcb_passive(only[0].hook if only is not None else _dispatch)


def _sync_native(address: int) -> None:
    """Put ``address``'s top registration into the C table (or take it out); caller holds
    _LOCK. If the table is full or a model has too many dofs, the whole outermost context goes
    over to the Python hook (the stacks have everything it needs)."""
    global _NATIVE_ON
    if not _NATIVE_ON or _native is None:
        return
    stack = _BY_ADDR.get(address)
    if stack:
        if not _native.register(address, stack[-1].rows):
            _native.clear()
            _NATIVE_ON = False
    else:
        _native.unregister(address)


def active_hook() -> str | None:
    """Which friction hook is in now: "native", "python", or None outside every context."""
    with _LOCK:
        if _DEPTH == 0:
            return None
        return "native" if _NATIVE_ON else "python"


def installed_models() -> int:
    """How many models currently have friction registered (0 outside every context)."""
    with _LOCK:
        return sum(1 for v in _BY_ID.values() if v)


@contextmanager
def friction_callback(
    model: mujoco.MjModel,
    frictions: Sequence[FrictionParams],
    dofs: Sequence[int],
    *,
    data: mujoco.MjData | None = None,
) -> Iterator[bool]:
    """Add -f2(θ'_i) to ``qfrc_passive[dofs[i]]`` of ``model``'s steps while the context is open.

    Args:
        model: the MjModel whose steps feel the friction (dispatch is per model).
        frictions: one FrictionParams per motor dof.
        dofs: the motor dof addresses (``model.jnt_dofadr`` of the motor joints).
        data: optional, the MjData that will be stepped: its arrays are looked up once (faster);
            other MjData of the same model still work.

    Yields:
        True when the hook is active for this model, False when every coulomb is 0 (then nothing
        is installed: friction off costs nothing).

    Raises:
        ParameterError: frictions and dofs differ in length, or a dof is out of range.

    The global ``mjcb_passive`` is set when the outermost context opens and restored (to what it
    was before) when it closes, also on an exception. Re-entering for the same model stacks: the
    innermost registration wins until it exits.
    """
    global _DEPTH, _PREVIOUS, _NATIVE_ON
    if len(frictions) != len(dofs):
        raise ParameterError(
            f"friction: expected one FrictionParams per motor dof ({len(dofs)}), "
            f"got {len(frictions)}"
        )
    for d in dofs:
        if not 0 <= int(d) < model.nv:
            raise ParameterError(f"friction: dof address {d} out of range 0..{model.nv - 1}")
    active = [(int(d), f) for d, f in zip(dofs, frictions, strict=True) if f.coulomb != 0.0]
    if not active:
        yield False
        return
    entry = _Entry([d for d, _ in active], [f for _, f in active], model, data)
    keys = ((_BY_ID, id(model)), (_BY_ADDR, _model_address(model)))
    with _LOCK:
        if _DEPTH == 0:
            import mujoco

            _PREVIOUS = mujoco.get_mjcb_passive()
            # native only when nothing foreign is there to be called for other models
            _NATIVE_ON = _PREVIOUS is None and native_available()
        _DEPTH += 1
        for table, key in keys:
            table.setdefault(key, []).append(entry)
        _sync_native(keys[1][1])
        _install_hook()
    try:
        yield True
    finally:
        with _LOCK:
            for table, key in keys:
                stack = table.get(key, [])
                # Remove this registration (normally the last one: contexts nest).
                for i in range(len(stack) - 1, -1, -1):
                    if stack[i] is entry:
                        del stack[i]
                        break
                if not stack:
                    table.pop(key, None)
            _DEPTH -= 1
            if _DEPTH == 0:
                import mujoco

                mujoco.set_mjcb_passive(_PREVIOUS)
                _PREVIOUS = None
                if _NATIVE_ON and _native is not None:
                    _native.clear()
                _NATIVE_ON = False
            else:
                _sync_native(keys[1][1])
                _install_hook()


@contextmanager
def hook_suspended() -> Iterator[None]:
    """Take any installed mjcb_passive off while MuJoCo compiles a model, then restore it.

    The binding cannot hand a model that is still being compiled to a Python callback (the
    compiler's forward pass raises "engine error: Python exception raised"), so building a
    model while a friction context is open elsewhere (another run in the same process) would
    fail. :func:`fjr_mj.model.build_model` compiles inside this context.
    """
    import mujoco

    with _LOCK:
        current = mujoco.get_mjcb_passive()
        if current is None:
            yield
            return
        mujoco.set_mjcb_passive(None)
        try:
            yield
        finally:
            mujoco.set_mjcb_passive(current)
