"""Determinant, linear solve and eigenvalues of small dense matrices inside the kernels.

Each calls the LAPACK routine numba's ``np.linalg.det``, ``np.linalg.solve`` and
``np.linalg.eigvals`` call (SciPy's ``dgetrf``, ``dgesv``, ``zgeev``) on the same
column-major copy, with the same workspace, and reads the result the same way, so the
numbers are those of ``np.linalg``; the errors too (``np.linalg.LinAlgError`` for
non-finite input or a singular system, ``ValueError`` when the eigenvalues do not
converge). Compiling these takes a fraction of a second, where numba's general
implementations (any shape, layout and dtype, with formatted error messages) took most of
the steady-state kernels' compile time. The routines are bound by name (an LLVM symbol
registered when this module loads), so the kernels calling them stay cacheable. The
routines come from SciPy's ``cython_lapack`` extension, loaded on its own, as is the
``cython_blas`` that numba's first compiled call imports: importing either through
``scipy.linalg`` loads that whole package, and NumPy's ``f2py`` with it, half a second
of a ``model point`` command. Every argument of a LAPACK routine is a pointer, given here
as an address into an array that the call is followed by a use of (:func:`_held`), so
that the array outlives the call.
"""

from __future__ import annotations

import importlib
import importlib.machinery
import importlib.util
import os
import sys
from types import ModuleType

import llvmlite.binding as llvm
import numpy as np
from numba import njit, types
from numba.extending import get_cython_function_address

_NO_VECTORS = 78
"""LAPACK's job letter ``N`` (no eigenvectors), as a byte"""


_CYTHON_LAPACK = "scipy.linalg.cython_lapack"


def _load_alone(name: str) -> ModuleType:
    """SciPy's Cython extension module ``scipy.linalg.<name>``, loaded from its file
    without the ``scipy.linalg`` package and registered under its full name, so that a
    later import of it, or of that package, uses this one (an extension module
    initialises once per process)."""
    full_name = f"scipy.linalg.{name}"
    if full_name in sys.modules:
        return sys.modules[full_name]
    folder = os.path.join(importlib.util.find_spec("scipy").submodule_search_locations[0], "linalg")
    for suffix in importlib.machinery.EXTENSION_SUFFIXES:
        path = os.path.join(folder, name + suffix)
        if os.path.exists(path):
            break
    else:
        return importlib.import_module(full_name)
    spec = importlib.util.spec_from_file_location(full_name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[full_name] = module
    try:
        spec.loader.exec_module(module)
    except BaseException:
        del sys.modules[full_name]
        raise
    return module


_load_alone("cython_lapack")
_load_alone("cython_blas")


def _routine(name: str, arguments: int) -> types.ExternalFunction:
    """SciPy's LAPACK ``name``, taking ``arguments`` pointers (passed as addresses)."""
    symbol = f"sim_bench_lapack_{name}"
    llvm.add_symbol(symbol, get_cython_function_address(_CYTHON_LAPACK, name))
    return types.ExternalFunction(symbol, types.void(*([types.uintp] * arguments)))


_dgetrf = _routine("dgetrf", 6)
_dgesv = _routine("dgesv", 8)
_zgeev = _routine("zgeev", 14)


@njit(cache=True)
def _held(size):
    """Called with the arrays' total size after a LAPACK call, which keeps them allocated
    until then (the addresses taken from them do not)."""
    return size


@njit(cache=True)
def _check_finite(a):
    for v in a.flat:
        if not np.isfinite(v):
            raise np.linalg.LinAlgError("Array must not contain infs or NaNs.")


@njit(cache=True)
def _column_major(a, out):
    """The entries of the square matrix ``a`` column by column into the start of ``out``."""
    n = a.shape[0]
    for j in range(n):
        for i in range(n):
            out[i + j * n] = a[i, j]


@njit(cache=True)
def det(a):
    """``np.linalg.det`` of a square float64 matrix: the LU factors' diagonal with the
    pivots' sign, summed in logarithms (0 when a pivot is exactly zero)."""
    n = a.shape[0]
    _check_finite(a)
    lu = np.empty(n * n, dtype=np.float64)
    _column_major(a, lu)
    ints = np.empty(n + 2, dtype=np.int32)  # n, info, pivots
    ints[0], ints[1] = n, 0
    at = ints.ctypes.data
    _dgetrf(at, at, lu.ctypes.data, at, at + 8, at + 4)
    _held(ints.size + lu.size)
    if ints[1] > 0:
        return 0.0
    if ints[1] < 0:
        raise ValueError("dgetrf rejected its arguments")
    sign = 1
    for k in range(n):
        sign = sign + (ints[2 + k] != (k + 1))
    sign = sign & 1
    if sign == 0:
        sign = -1
    log_abs = 0.0
    for k in range(n):
        v = lu[k + k * n]
        if v < 0.0:
            sign = -sign
            v = -v
        log_abs = log_abs + np.log(v)
    return (sign + 0.0) * np.exp(log_abs)


@njit(cache=True)
def solve(a, b):
    """``np.linalg.solve`` of the square float64 system a x = b for one right-hand side."""
    n = a.shape[0]
    _check_finite(a)
    _check_finite(b)
    reals = np.empty(n * n + n, dtype=np.float64)  # the matrix column by column, then b
    _column_major(a, reals)
    for i in range(n):
        reals[n * n + i] = b[i]
    ints = np.empty(n + 3, dtype=np.int32)  # n, right-hand sides, info, pivots
    ints[0], ints[1], ints[2] = n, 1, 0
    at, real = ints.ctypes.data, reals.ctypes.data
    _dgesv(at, at + 4, real, at, at + 12, real + 8 * n * n, at, at + 8)
    _held(ints.size + reals.size)
    if ints[2] > 0:
        raise np.linalg.LinAlgError("Matrix is singular to machine precision.")
    if ints[2] < 0:
        raise ValueError("dgesv rejected its arguments")
    return reals[n * n:].copy()


@njit(cache=True)
def eigvals(a):
    """``np.linalg.eigvals`` of a square complex128 matrix (``zgeev`` without eigenvectors,
    with the workspace its query asks for)."""
    n = a.shape[0]
    _check_finite(a)
    values = np.empty(n * n + n + 3, dtype=np.complex128)  # the matrix, eigenvalues, left and right vector, query
    _column_major(a, values)
    ints = np.empty(4, dtype=np.int32)  # n, 1, workspace size, info
    ints[0], ints[1], ints[2], ints[3] = n, 1, -1, 0
    job = np.empty(1, dtype=np.uint8)
    job[0] = _NO_VECTORS
    rwork = np.empty(2 * n, dtype=np.float64)
    at, value, letter = ints.ctypes.data, values.ctypes.data, job.ctypes.data
    w, vl, vr, query = value + 16 * n * n, value + 16 * (n * n + n), value + 16 * (n * n + n + 1), value + 16 * (n * n + n + 2)
    _zgeev(letter, letter, at, value, at, w, vl, at + 4, vr, at + 4, query, at + 8, rwork.ctypes.data, at + 12)
    _held(ints.size + job.size + values.size + rwork.size)
    if ints[3] < 0:
        raise ValueError("zgeev rejected its arguments")
    ints[2] = np.int32(values[n * n + n + 2].real)
    work = np.empty(ints[2], dtype=np.complex128)
    _zgeev(letter, letter, at, value, at, w, vl, at + 4, vr, at + 4, work.ctypes.data, at + 8, rwork.ctypes.data, at + 12)
    _held(ints.size + job.size + values.size + rwork.size + work.size)
    if ints[3] > 0:
        raise ValueError("Internal algorithm failed to converge.")
    if ints[3] < 0:
        raise ValueError("zgeev rejected its arguments")
    return values[n * n:n * n + n].copy()
