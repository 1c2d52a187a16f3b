"""Fast repeated numeric evaluation of a CasADi function (``Function.buffer``).

A plain ``F(x, ...)`` call from Python costs ~150 us (argument conversion to DM); the buffer path
evaluates the same SX virtual machine on preallocated numpy memory in a few microseconds, which is
what closed-loop simulation needs.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

__all__ = ["FastFunction"]


class FastFunction:
    """``FastFunction(F)(*inputs) -> list of output arrays`` (views, overwritten by the next call:
    copy what you keep)."""

    def __init__(self, F: ca.Function) -> None:
        self.function = F
        self._buf, self._eval = F.buffer()
        self._in = [np.zeros(F.numel_in(i)) for i in range(F.n_in())]
        self._out = [np.zeros(F.numel_out(i)) for i in range(F.n_out())]
        for i, a in enumerate(self._in):
            # the SWIG wrapper takes the buffer's size from the buffer (its .pyi says otherwise)
            self._buf.set_arg(i, a.data)  # type: ignore[call-arg]
        for i, o in enumerate(self._out):
            self._buf.set_res(i, o.data)  # type: ignore[call-arg]

    def __call__(self, *inputs: np.ndarray | float) -> list[np.ndarray]:
        if len(inputs) != len(self._in):
            raise TypeError(f"{self.function.name()} takes {len(self._in)} inputs")
        for dst, src in zip(self._in, inputs, strict=True):
            dst[:] = src
        self._eval()
        return self._out
