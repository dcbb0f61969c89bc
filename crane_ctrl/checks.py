"""Input checks shared by every numerical entry point (scipy.linalg style).

One module owns the rules, so every validator applies the same ones:

- arrays are real numbers: a complex, boolean, string or object array is
  refused (``np.asarray(z, dtype=float)`` would drop an imaginary part with
  only a ComplexWarning, and take True as 1);
- a scalar is a real number (``int``, ``float``, NumPy's real scalars or a
  0-d real array), never ``bool`` (``r=True`` is not r = 1) nor a string;
- one symmetry rule (`symmetric`): ``||M - M'||_F <= SYM_RTOL ||M||_F``, after
  which the symmetric part ``(M + M') / 2`` is used; beyond it the matrix is
  refused with a message about symmetry. (SciPy's CARE solver refuses any
  asymmetry above ~100 eps, so a matrix that passed a looser check and went
  on unsymmetrised used to fail there with a misleading Riccati message.)

Every error is an :class:`~crane_ctrl.errors.InputError` (a ``ValueError``),
one line naming the value and what was expected.
"""

from __future__ import annotations

import math
import numbers

import numpy as np

from .errors import InputError

#: Relative asymmetry ``||M - M'||_F / ||M||_F`` accepted (and symmetrised away).
SYM_RTOL = 1e-10
#: An eigenvalue above ``-PSD_RTOL ||M||_2`` counts as >= 0 (rounding of a PSD matrix).
PSD_RTOL = 1e-12


def real_array(value, name: str) -> np.ndarray:
    """``value`` as a float ndarray; InputError unless its entries are real numbers."""
    if value.__class__ is np.ndarray and value.dtype == np.float64:
        return value  # the common case, without a copy or a conversion
    arr = np.asarray(value)
    kind = arr.dtype.kind
    if kind == "c":
        imag = np.abs(arr.imag)
        raise InputError(f"{name} must be real-valued; got a complex array "
                         f"(max |imaginary part| = {float(imag.max()) if imag.size else 0:.3g})")
    if kind == "b":
        raise InputError(f"{name} must hold numbers; got a boolean array")
    if kind == "O":  # a ragged or mixed list: each entry must be a real number
        for v in arr.flat:
            if not _is_real(v):
                raise InputError(f"{name} must hold real numbers; got an entry {v!r}")
        try:
            return arr.astype(float)
        except (TypeError, ValueError):
            raise InputError(f"{name} must be an array of real numbers; got {value!r}") \
                from None
    if kind not in "iuf":
        raise InputError(f"{name} must hold real numbers; got an array of dtype {arr.dtype} "
                         f"({_short(value)})")
    return arr.astype(float, copy=False)


def _is_real(v) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, (bool, np.bool_))


_ONES: dict = {}  # length -> np.ones(length), the dot of all_finite


def all_finite(arr: np.ndarray) -> bool:
    """``np.all(np.isfinite(arr))`` for a 1-D float64 array, usually as one BLAS dot with
    ones: inf and NaN propagate through the dot as through a sum, without a ufunc
    reduction's overhead (several microseconds on a 6-vector, about the cost of a whole
    C filter update); a dot that overflows on finite entries is decided by
    ``np.isfinite``."""
    ones = _ONES.get(arr.size)
    if ones is None:
        ones = _ONES[arr.size] = np.ones(arr.size)
    return math.isfinite(arr.dot(ones)) or bool(np.isfinite(arr).all())


def plain(value):
    """``value`` for an error message: a NumPy scalar as its Python value (its repr
    ``-1.0``, not NumPy 2's ``np.float64(-1.0)``), anything else as it is."""
    return value.item() if isinstance(value, np.generic) else value


def _short(value) -> str:
    """repr of :func:`plain` ``(value)``, cut to 60 characters."""
    text = repr(plain(value))
    return text if len(text) <= 60 else text[:57] + "..."


def real_number(value, name: str) -> float:
    """A real scalar as float: int, float, NumPy real scalar or 0-d real array.

    Refuses bool (``True`` is not 1 here), complex, strings and None with an
    InputError naming ``name``; non-finite values are returned (callers decide).
    """
    if isinstance(value, np.ndarray) and value.ndim == 0:
        value = value[()]
    if not _is_real(value):
        raise InputError(f"{name} must be a real number; got {_short(value)} "
                         f"({type(value).__name__})")
    return float(value)


def positive(value, name: str) -> float:
    """A finite real number > 0 as float (InputError otherwise)."""
    v = real_number(value, name)
    if not (math.isfinite(v) and v > 0):
        raise InputError(f"{name} must be a finite positive number; got {_short(value)}")
    return v


def finite_matrix(value, name: str, shape=None) -> np.ndarray:
    """A finite real 2-D float array, of ``shape`` if given (InputError otherwise)."""
    arr = real_array(value, name)
    if arr.ndim != 2 or (shape is not None and arr.shape != tuple(shape)):
        want = f"({shape[0]}, {shape[1]})" if shape is not None else "a 2-D shape"
        raise InputError(f"{name} must have shape {want}; got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name} must be finite; got non-finite entries")
    return arr


def symmetric(arr: np.ndarray, name: str, *, definite: str | None = None) -> np.ndarray:
    """The symmetric part of the square matrix ``arr`` under the one symmetry rule.

    Parameters
    ----------
    arr : (n, n) finite float ndarray (e.g. from `finite_matrix`)
    name : str, used in the messages
    definite : None, "psd" or "pd"
        Also require positive semi-definiteness (smallest eigenvalue >=
        ``-PSD_RTOL ||M||_2``) or definiteness (smallest eigenvalue > 0).

    Returns
    -------
    (n, n) ndarray ``(arr + arr') / 2`` (a new array).

    Raises
    ------
    InputError
        Not square; ``||arr - arr'||_F > SYM_RTOL ||arr||_F``; not (semi-)definite.
    """
    if arr.ndim != 2 or arr.shape[0] != arr.shape[1]:
        raise InputError(f"{name} must be a square matrix; got shape {arr.shape}")
    # the tests on arr / max|arr| (same ratios; no overflow for entries up to 1e308)
    big = float(np.abs(arr).max()) if arr.size else 0.0
    unit = arr / big if big > 0 else arr
    asym = float(np.linalg.norm(unit - unit.T))
    scale = float(np.linalg.norm(unit))
    if not asym <= SYM_RTOL * scale:
        raise InputError(f"{name} must be symmetric: ||{name} - {name}'||_F = {asym * big:.3g} "
                         f"exceeds {SYM_RTOL:g} ||{name}||_F = {SYM_RTOL * scale * big:.3g}")
    sym = 0.5 * arr + 0.5 * arr.T
    if definite is not None:
        unit_sym = 0.5 * (unit + unit.T)
        eig_min = float(np.linalg.eigvalsh(unit_sym)[0])
        if definite == "pd" and not eig_min > 0:
            raise InputError(f"{name} must be positive definite; got smallest eigenvalue "
                             f"{eig_min * big:.3g}")
        if definite == "psd" and eig_min < -PSD_RTOL * np.linalg.norm(unit_sym, 2):
            raise InputError(f"{name} must be positive semi-definite; got smallest "
                             f"eigenvalue {eig_min * big:.3g}")
    return sym
