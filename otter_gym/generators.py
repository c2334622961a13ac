"""numpy ``Generator`` objects used from compiled code without unboxing them on every call.

numba can take a :class:`numpy.random.Generator` as an argument, and its methods then draw
from the generator's own bit generator, so the stream is numpy's bit for bit.  But unboxing a
generator costs about 7 µs per call (it walks ``bit_generator.ctypes`` through Python), which
is most of an episode reset and all of a batch step's budget.  The bit generator's C interface
— a state pointer and three function pointers — is fixed for the object's lifetime, so this
module reads it once (:func:`generator_pointers`) and rebuilds numba's generator value from
those integers inside compiled code (:func:`generator_from_pointers`), at no cost.

Whoever stores the pointers must keep the generator object alive as long as they are used
(:class:`GeneratorTable` does both); after a pickle round trip or a deep copy the pointers
belong to the old objects and must be read again (:meth:`GeneratorTable.__setstate__`).
Compiled draws do not take numpy's ``bit_generator.lock``: a generator drawn from in compiled
code must not be drawn from by another thread at the same time (each env owns its generators).
"""

from __future__ import annotations

import ctypes

import numpy as np
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

__all__ = ["N_POINTERS", "GeneratorTable", "generator_from_pointers", "generator_pointers"]

N_POINTERS = 6
"""state_address, state, next_uint64, next_uint32, next_double, bit_generator (numba's order)."""


def generator_pointers(rng: np.random.Generator) -> np.ndarray:
    """The C interface of ``rng``'s bit generator as ``N_POINTERS`` uint64 (valid while ``rng`` lives)."""
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"expected a numpy.random.Generator, got {type(rng).__name__}")
    c = rng.bit_generator.ctypes

    def address(fn) -> int:
        return ctypes.cast(fn, ctypes.c_void_p).value

    return np.array([c.state_address, c.state.value, address(c.next_uint64), address(c.next_uint32),
                     address(c.next_double), c.bit_generator.value], dtype=np.uint64)  # fmt: skip


@intrinsic
def generator_from_pointers(typingctx, pointers):
    """Inside compiled code: the generator whose :func:`generator_pointers` are ``pointers``.

    It is numba's own generator value (the methods, hence the streams, are numba's
    reproductions of numpy's), with no Python object behind it: it must not be returned to
    Python.
    """
    sig = types.npy_rng(pointers)

    def codegen(context, builder, signature, args):
        arr = context.make_array(signature.args[0])(context, builder, args[0])

        def member(k):
            return builder.load(cgutils.gep(builder, arr.data, k))

        bitgen = cgutils.create_struct_proxy(types.npy_bitgen)(context, builder)
        bitgen.parent = cgutils.get_null_value(bitgen.parent.type)
        bitgen.state_address = member(0)
        bitgen.state = member(1)
        bitgen.fnptr_next_uint64 = member(2)
        bitgen.fnptr_next_uint32 = member(3)
        bitgen.fnptr_next_double = member(4)
        bitgen.bit_generator = member(5)
        gen = cgutils.create_struct_proxy(signature.return_type)(context, builder)
        gen.bit_generator = bitgen._getvalue()
        gen.meminfo = cgutils.get_null_value(gen.meminfo.type)  # no Python object to keep alive
        gen.parent = cgutils.get_null_value(gen.parent.type)
        return gen._getvalue()

    return sig, codegen


class GeneratorTable:
    """One generator per row and the table of their pointers for compiled code.

    Every row always holds a live generator (one shared unseeded placeholder until :meth:`set`
    is called), so no compiled draw can follow a dangling pointer.
    """

    def __init__(self, n: int):
        placeholder = np.random.default_rng()
        self.generators: list[np.random.Generator] = [placeholder] * n
        self.pointers = np.tile(generator_pointers(placeholder), (n, 1))

    def set(self, i: int, rng: np.random.Generator) -> None:
        """Row ``i`` draws from ``rng`` from now on."""
        if rng is not self.generators[i]:
            self.pointers[i] = generator_pointers(rng)
            self.generators[i] = rng

    def __getstate__(self) -> dict:
        return {"generators": self.generators}  # pointers are addresses in this process only

    def __setstate__(self, state: dict) -> None:
        self.generators = list(state["generators"])  # (a shallow copy must not share the list)
        self.pointers = np.zeros((len(self.generators), N_POINTERS), dtype=np.uint64)
        for i, g in enumerate(self.generators):  # (a deep copy keeps shared generators shared)
            self.pointers[i] = generator_pointers(g)
