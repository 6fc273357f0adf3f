"""Numba's start-up check for a BLAS, without importing all of ``scipy.linalg``.

At the first compilation (or cache load) in a process, Numba initialises its registries,
and ``numba.np.arraymath`` checks at import that a BLAS is available by importing
``scipy.linalg.cython_blas``. That import runs ``scipy.linalg/__init__.py`` first, which
imports most of SciPy's linear algebra and its array-API layer: about 0.25 s of a
0.5 s first dispatch (measured with cProfile on a warm ``suffusion run --backend fast``;
``benchmarks/README.md``). The kernels of this package use no BLAS.

:func:`import_numba_arraymath` imports ``numba.np.arraymath`` with
``scipy.linalg.cython_blas`` loaded straight from its extension file: the genuine module,
so Numba's check passes exactly as it would, and BLAS calls compiled later work. The
entry is removed from ``sys.modules`` afterwards, so a later ``import scipy.linalg``
follows the normal path (CPython keeps an extension module loaded once per process, and
that import returns the same module object). Where anything is unusual (SciPy absent,
``scipy.linalg`` or ``numba.np.arraymath`` already imported, no extension file found),
it does nothing and Numba imports as usual.
"""

from __future__ import annotations

import importlib.machinery
import importlib.util
import sys
from pathlib import Path

_BLAS = "scipy.linalg.cython_blas"


def _direct_cython_blas():
    """The ``scipy.linalg.cython_blas`` extension module, loaded from its file without
    its package, or None."""
    try:
        import scipy  # the top-level package only (~20 ms); Numba reads scipy.__config__
    except ImportError:
        return None
    base = Path(scipy.__file__).parent / "linalg"
    for suffix in importlib.machinery.EXTENSION_SUFFIXES:
        path = base / f"cython_blas{suffix}"
        if path.is_file():
            spec = importlib.util.spec_from_file_location(_BLAS, path)
            if spec is None or spec.loader is None:
                return None
            module = importlib.util.module_from_spec(spec)
            spec.loader.exec_module(module)
            return module
    return None


def import_numba_arraymath() -> bool:
    """Import ``numba.np.arraymath`` with the direct ``cython_blas``; True if it did."""
    if "numba.np.arraymath" in sys.modules or "scipy.linalg" in sys.modules:
        return False
    if _BLAS in sys.modules:
        return False
    try:
        module = _direct_cython_blas()
    except Exception:  # an unusual SciPy layout: let Numba import it its own way
        return False
    if module is None:
        return False
    sys.modules[_BLAS] = module
    try:
        import numba.np.arraymath  # noqa: F401
    finally:
        if sys.modules.get(_BLAS) is module:
            del sys.modules[_BLAS]
    return True
