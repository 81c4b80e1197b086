"""OR-Tools, if installed (the ``exact`` extra), and the model's number conventions."""

from __future__ import annotations

from typing import Any

import numpy as np

try:  # the optional extra
    from ortools.sat.python import cp_model as cp
except ImportError as _exc:  # pragma: no cover - exercised only without the extra
    cp = None  # type: ignore[assignment]
    IMPORT_ERROR: ImportError | None = _exc
else:
    IMPORT_ERROR = None

INSTALL_HINT = ("the CP-SAT solver needs the exact extra: pip install 'mrplan[exact]' "
                "(ortools>=9.10)")

#: magnitude the scalarised (weighted or cost) objective is scaled to, as an integer
OBJ_SCALE = 1e12
#: values within this many units of an integer are that integer (float noise, not rounding)
SNAP = 1e-6
#: "no arc": a travel that cannot be made (a robot that does not move), in model units
BIG = np.iinfo(np.int64).max // 4
#: above this many circuit arcs CP-SAT is told to presolve lightly (the greenhouse has 3,362)
LARGE_ARCS = 10_000

Lit = Any  # True, False or a CP-SAT literal


def require() -> None:
    """Raise the ImportError with the install hint when OR-Tools is missing."""
    if cp is None:
        raise ImportError(f"{INSTALL_HINT} ({IMPORT_ERROR})")


def ceil_units(v: np.ndarray) -> np.ndarray:
    """Round up to integers, except values that already are integers up to float noise."""
    v = np.asarray(v, np.float64)
    n = np.round(v)
    return np.where(np.abs(v - n) <= SNAP, n, np.ceil(v)).astype(np.int64)


def is_var(x: Lit) -> bool:
    return x is not True and x is not False


def enforce(ct: Any, *lits: Lit) -> None:
    """Make ``ct`` conditional on the literals among ``lits`` that are variables."""
    vs = [v for v in lits if is_var(v)]
    if vs:
        ct.only_enforce_if(vs)
