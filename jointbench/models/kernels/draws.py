"""A ``numpy.random.Generator``'s bit generator handed to compiled kernels cheaply.

Numba's nopython functions accept a :class:`numpy.random.Generator` and draw from its
bit generator with numpy's own algorithms (``rng.standard_normal()`` and
``rng.random()`` element by element in C order give numpy's ``rng.standard_normal(shape)``
and ``rng.random(n)``, and leave the generator where numpy would). But passing the
Generator itself costs 8-13 µs a call here: numba types it in Python and unboxes its
bit generator through three ``ctypes.cast`` calls every time, against about 0.3 µs for an
array argument. A proposal makes one such call per stage, and that overhead ate the
gain of drawing inside (issue 16).

So the kernels take a :func:`handle` instead: the addresses numba's unboxing reads (the
bit generator's state and its ``next_uint64`` / ``next_uint32`` / ``next_double``
functions, from ``rng.bit_generator.ctypes``), as a ``uint64`` array, and rebuild the
numba Generator from it with :func:`generator` inside the kernel. The draws are the
Generator's own, so the values and the state after are numpy's (tested against numpy
in ``tests/test_pf_proposal_kernels.py``).

The handle is valid only while its Generator lives: the caller holds ``rng`` for the
call, and :func:`handle` keeps the last Generator it saw alive with its handle (one
entry, compared by identity, so an address is never reused for another generator).

:func:`supported` checks once, compiled, that this numba builds the Generator from the
handle and draws numpy's values; if not (a numba whose Generator model differs), the
callers keep their numpy-drawn path.
"""

from __future__ import annotations

import ctypes
import functools

import numpy as np
from numba import njit, types
from numba.core import cgutils
from numba.extending import intrinsic

from jointbench.models.kernels.scalar import CACHE

_BIT_GENERATOR = types.NumPyRandomBitGeneratorType("bit_generator")
_GENERATOR = types.NumPyRandomGeneratorType("rng")
#: The numba Generator struct's members (numba's NumPyRandomGeneratorTypeModel).
_GENERATOR_MEMBERS = {"bit_generator", "meminfo", "parent"}
#: The handle's fields, in order (numba's NumPyRngBitGeneratorModel members).
_FIELDS = (
    "state_address",
    "state",
    "fnptr_next_uint64",
    "fnptr_next_uint32",
    "fnptr_next_double",
    "bit_generator",
)


def layout_is_known(bit_members: tuple[str, ...], rng_members: tuple[str, ...]) -> bool:
    """Whether numba's bit-generator and Generator structs have exactly the members
    :func:`generator` fills (their names as numba's data models list them)."""
    return set(bit_members) == {"parent", *_FIELDS} and set(rng_members) == _GENERATOR_MEMBERS


@intrinsic
def generator(typingctx, handle):
    """The numba Generator over the bit generator whose addresses ``handle`` holds.

    ``handle``: a ``uint64`` array of :func:`handle`. No Python object is attached (the
    Generator cannot be returned to Python from the kernel; nothing here does).
    """
    if not (isinstance(handle, types.Array) and handle.dtype == types.uint64):
        return None
    sig = _GENERATOR(handle)

    def codegen(context, builder, signature, args):
        # Every member filled, or no kernel: a numba whose structs gained or renamed a
        # member fails to compile here (supported() then says False) instead of running
        # with a member left unset.
        bit_members = context.data_model_manager[_BIT_GENERATOR]._fields
        rng_members = context.data_model_manager[signature.return_type]._fields
        if not layout_is_known(bit_members, rng_members):
            raise TypeError(
                f"numba's Generator layout is not the one known here: {bit_members}, {rng_members}"
            )
        array = context.make_array(signature.args[0])(context, builder, args[0])
        bits = cgutils.create_struct_proxy(_BIT_GENERATOR)(context, builder)
        bits.parent = cgutils.get_null_value(bits.parent.type)
        for k, name in enumerate(_FIELDS):
            slot = builder.gep(array.data, [context.get_constant(types.intp, k)])
            setattr(bits, name, builder.load(slot))
        rng = cgutils.create_struct_proxy(signature.return_type)(context, builder)
        rng.bit_generator = bits._getvalue()
        # no meminfo: the caller's reference keeps the Generator alive for the call
        rng.meminfo = cgutils.get_null_value(rng.meminfo.type)
        rng.parent = cgutils.get_null_value(rng.parent.type)
        return rng._getvalue()

    return sig, codegen


#: (Generator, its handle): one entry, replaced whole (one assignment, so a thread never
#: sees one Generator's handle paired with another's).
_LAST: tuple = (None, None)


def handle(rng: np.random.Generator) -> np.ndarray:
    """The addresses of ``rng``'s bit generator for :func:`generator`, shape (6,) uint64.

    Cached for the last Generator seen (a run passes the same one every frame); that
    Generator is kept alive with it, so the addresses stay valid.
    """
    global _LAST
    last = _LAST
    if last[0] is rng:
        return last[1]
    c = rng.bit_generator.ctypes

    def address(function) -> int:
        return ctypes.cast(function, ctypes.c_void_p).value

    values = (
        c.state_address,
        c.state.value,
        address(c.next_uint64),
        address(c.next_uint32),
        address(c.next_double),
        c.bit_generator.value,
    )
    out = np.array(values, dtype=np.uint64)
    _LAST = (rng, out)
    return out


@njit(cache=CACHE, fastmath=False, error_model="numpy", nogil=True)
def _probe_kernel(h, out) -> float:
    rng = generator(h)
    for i in range(out.shape[0]):
        out[i] = rng.standard_normal()
    return rng.random()


@functools.cache
def supported() -> bool:
    """Whether in-kernel draws through :func:`handle` work here and are numpy's (checked
    once: 8 normals and a uniform against numpy's on the same seed)."""
    try:
        drawn = np.empty(8)
        kernel_rng = np.random.default_rng(16)
        u = _probe_kernel(handle(kernel_rng), drawn)
        numpy_rng = np.random.default_rng(16)
        same = np.array_equal(drawn, numpy_rng.standard_normal(8)) and u == numpy_rng.random()
        return bool(same and kernel_rng.random() == numpy_rng.random())
    except Exception:  # any failure to build or run it: the numpy-drawn path
        return False
    finally:
        _forget()


def _forget() -> None:
    """Drop the cached handle (and the reference keeping its Generator alive)."""
    global _LAST
    _LAST = (None, None)
