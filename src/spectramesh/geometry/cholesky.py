"""A sparse symmetric positive-definite factor, solved for many right-hand sides at once.

CHOLMOD through :mod:`cholespy` (the fast path; it reads the lower triangle of the
matrix), with :func:`scipy.sparse.linalg.splu` as the fallback where cholespy is missing
or refuses the matrix.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..errors import InputError

__all__ = ["SPDSolver"]


class SPDSolver:
    """Factor a sparse symmetric positive-definite matrix once; solve many times.

    Parameters
    ----------
    A : (n, n) scipy.sparse matrix
        Symmetric positive definite.

    Attributes
    ----------
    backend : str
        ``"cholespy"`` or ``"splu"``: which factorisation is in use.
    """

    def __init__(self, A) -> None:
        A = sp.csr_matrix(A, dtype=np.float64)
        n = A.shape[0]
        if A.shape != (n, n):
            raise InputError(f"matrix must be square, got {A.shape}")
        self.n = n
        self._chol = None
        self._lu = None
        if n == 0:
            self.backend = "empty"
            return
        try:
            # defers cholespy: optional here, splu is the fallback where it is missing
            from cholespy import CholeskySolverD, MatrixType

            low = sp.tril(A).tocoo()
            self._chol = CholeskySolverD(
                n, low.row.astype(np.int32), low.col.astype(np.int32),
                np.ascontiguousarray(low.data), MatrixType.COO,
            )
            self.backend = "cholespy"
        except (ImportError, ValueError, RuntimeError):
            self._lu = spla.splu(A.tocsc())
            self.backend = "splu"

    def solve(self, B) -> np.ndarray:
        """Return ``A^{-1} B`` for ``B (n,)`` or ``(n, k)``."""
        B = np.ascontiguousarray(B, dtype=np.float64)
        if B.shape[0] != self.n:
            raise InputError(f"right-hand side has {B.shape[0]} rows, matrix {self.n}")
        if self.n == 0 or B.size == 0:
            return np.zeros_like(B)
        if self._chol is not None:
            X = np.empty_like(B)
            self._chol.solve(B, X)
            return X
        return self._lu.solve(B)
