"""The start-up shortcut for Numba's BLAS check (suffusion._numba_startup)."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import pytest

pytest.importorskip("numba")
pytest.importorskip("scipy")


def _run(code: str) -> str:
    proc = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True, check=False
    )
    assert proc.returncode == 0, proc.stderr
    return proc.stdout.strip()


def test_kernels_import_leaves_scipy_linalg_unimported_and_blas_usable():
    out = _run(
        """
        import sys
        import suffusion.kernels
        import numba.np.arraymath as am
        print("linalg" if "scipy.linalg" in sys.modules else "no-linalg")
        print("entry" if "scipy.linalg.cython_blas" in sys.modules else "no-entry")
        print(am._HAVE_BLAS)
        # BLAS and LAPACK compiled afterwards work, and scipy.linalg imports normally
        import numba
        import numpy as np

        @numba.njit
        def f(a, b):
            return np.dot(a, b), np.linalg.solve(a, b)

        a = np.array([[4.0, 1.0], [1.0, 3.0]])
        b = np.array([1.0, 2.0])
        x, y = f(a, b)
        print(np.array_equal(x, a @ b), np.allclose(a @ y, b))
        import scipy.linalg
        import scipy.linalg.cython_blas as cb

        print(scipy.linalg.cython_blas is cb, "dgemm" in cb.__pyx_capi__)
        """
    )
    assert out.splitlines() == ["no-linalg", "no-entry", "True", "True True", "True True"]


def test_does_nothing_when_scipy_linalg_is_already_imported():
    out = _run(
        """
        import scipy.linalg
        from suffusion._numba_startup import import_numba_arraymath
        import numba.np.arraymath as am
        print(import_numba_arraymath(), am._HAVE_BLAS)
        """
    )
    assert out == "False True"
