"""Calling a compiled function by its address from compiled code.

A user's plant (an expression plant or a decorated numba function) is compiled on its own,
as a C-callable ``numba.cfunc``, and the closed-loop families call it through its address,
which travels in the packed integer layout ``ip`` (engine header slot ``IP_PLANT_FN``).  The
family kernels therefore stay compiled and cached once per family, whatever the plant: a new
plant costs the compilation of its own small function only (docs/architecture.md, "Plants").

The C signature of every plant function (:data:`PLANT_SIGNATURE`)::

    void plant(int64 what, double t, const double *x, const double *u,
               const double *p, double *out)

``what`` selects the quantity written into ``out`` (:data:`DERIV`, :data:`CANON`, …), ``x``
is the plant state, ``u`` the plant inputs (the actuator chain's outputs), ``p`` the plant's
parameter block.
"""

from __future__ import annotations

from typing import Any

from llvmlite import ir
from numba import types
from numba.extending import intrinsic

#: ``what`` codes of a plant function.
DERIV = 0  # out[0:nx] = ẋ = f(t, x, u)
CANON = 1  # out[0:n] = canonical coordinates z_1..z_n (P1 eqs. 7-12); u unused
SF_F = 2  # out[0:nx] = f_{j,i}(t, x, u) of P2's strict-feedback form (eq. 1)
SF_G = 3  # out[0:nx] = g_{j,i}(t, x); u unused
SF_D = 4  # out[0:nx] = d_{j,i}(t, x); u unused
REF = 5  # out[0:3] = (y_d, ẏ_d, ÿ_d)(t) of a reference expression; x, u unused
GAIN = 6  # out[0] = ∂ż_n/∂v, P1's input gain b (spec §1.2), for the checks at validation

#: numba signature of a plant function (see the module docstring).
PLANT_SIGNATURE = types.void(types.int64, types.float64, types.CPointer(types.float64),
                             types.CPointer(types.float64), types.CPointer(types.float64),
                             types.CPointer(types.float64))


def call_plant(addr: int, what: int, t: float, x: Any, u: Any, p: Any, out: Any) -> None:
    """Call the plant function at ``addr`` (compiled code only; see :func:`_call_plant`).

    In interpreted copies of the loop (Python plants) this global is rebound to the plant's
    Python stand-in; called from plain Python it refuses.
    """
    raise TypeError("call_plant runs in compiled code only")


@intrinsic
def _call_plant(typingctx: Any, addr: types.Type, what: types.Type, t: types.Type,
                x: types.Type, u: types.Type, p: types.Type, out: types.Type) -> Any:
    """Call ``void (*addr)(int64, double, double*, double*, double*, double*)``.

    The four arrays are passed by their data pointers (1-D float64, contiguous: the callers
    pass views of the packed arrays).
    """
    arrays = (x, u, p, out)
    if not (isinstance(addr, types.Integer) and isinstance(what, types.Integer)
            and isinstance(t, types.Float)
            and all(isinstance(a, types.Array) and a.dtype == types.float64 for a in arrays)):
        return None
    sig = types.void(addr, what, t, x, u, p, out)

    def codegen(context: Any, builder: Any, sig: Any, args: Any) -> Any:
        dbl = ir.DoubleType()
        i64 = ir.IntType(64)
        fnty = ir.FunctionType(ir.VoidType(), [i64, dbl] + [dbl.as_pointer()] * 4)
        fptr = builder.inttoptr(context.cast(builder, args[0], sig.args[0], types.int64),
                                fnty.as_pointer())
        ptrs = [context.make_array(ty)(context, builder, val).data
                for ty, val in zip(sig.args[3:], args[3:], strict=True)]
        builder.call(fptr, [context.cast(builder, args[1], sig.args[1], types.int64),
                            context.cast(builder, args[2], sig.args[2], types.float64), *ptrs])
        return context.get_dummy_value()

    return sig, codegen


def _install() -> None:
    from numba.extending import overload

    @overload(call_plant, inline="always")
    def _call_plant_ol(addr, what, t, x, u, p, out):  # no annotations (numba compares them)
        return lambda addr, what, t, x, u, p, out: _call_plant(addr, what, t, x, u, p, out)


_install()
