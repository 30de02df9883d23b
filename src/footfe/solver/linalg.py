"""Sparse linear solvers behind one call.

``LinearSolver(backend="auto")`` factorises symmetric positive-definite tangents with CHOLMOD
(SuiteSparse, via scikit-sparse; its symbolic analysis is computed once per sparsity pattern and
reused every Newton iteration) and falls back to a general sparse LU (SciPy's SuperLU) when the
matrix is not positive definite (e.g. past a buckling point) or CHOLMOD is not installed.
Measured choices are in benchmarks/bench_linear.py and the README.

Example
-------
>>> import scipy.sparse as sp, numpy as np
>>> K = sp.diags([2.0, 3.0]).tocsc()
>>> LinearSolver().solve(K, np.array([2.0, 3.0]))
array([1., 1.])
"""

from __future__ import annotations

import warnings

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from footfe.errors import LinearSolverError

try:  # CHOLMOD needs Debian's libsuitesparse-dev at build time (see .ci/run)
    from sksparse import cholmod as _cholmod
except ImportError:  # pragma: no cover - exercised on machines without SuiteSparse
    _cholmod = None

BACKENDS = ("auto", "cholmod", "superlu")


def available_backends() -> list[str]:
    return [b for b in BACKENDS[1:] if b != "cholmod" or _cholmod is not None]


class LinearSolver:
    """Solves K x = b for sparse K (n, n). ``backend``: 'auto', 'cholmod' or 'superlu'.

    ``last_backend`` says which factorisation the last solve used.
    """

    def __init__(self, backend: str = "auto") -> None:
        if backend not in BACKENDS:
            raise LinearSolverError(f"unknown linear solver backend {backend!r}; choose one of {BACKENDS}")
        if backend == "cholmod" and _cholmod is None:
            raise LinearSolverError(
                "backend 'cholmod' needs scikit-sparse: apt-get install libsuitesparse-dev libopenblas0-pthread "
                "&& pip install 'scikit-sparse>=0.4.16,<0.5' (or use backend='superlu')"
            )
        self.backend = backend
        self._symbolic = None
        self._pattern_key: tuple | None = None
        self.last_backend = ""

    def solve(self, K: sp.spmatrix, b: np.ndarray, symmetric: bool = True) -> np.ndarray:
        K = sp.csc_matrix(K)
        if K.shape[0] == 0:
            return np.zeros_like(b)
        if not symmetric and self.backend == "auto" and _cholmod is not None:
            x = self._preconditioned_gmres(K, b)
            if x is not None:
                return x
        use_cholmod = self.backend == "cholmod" or (self.backend == "auto" and _cholmod is not None and symmetric)
        if use_cholmod:
            try:
                x = self._cholmod(K, b)
                self.last_backend = "cholmod"
                return x
            except _cholmod.CholmodNotPositiveDefiniteError:
                if self.backend == "cholmod":
                    raise LinearSolverError(
                        "tangent stiffness is not positive definite (unstable material state, buckling, or a "
                        "mechanism); use backend='auto' to fall back to LU"
                    ) from None
        return self._lu(K, b)

    def _cholmod(self, K: sp.csc_matrix, b: np.ndarray) -> np.ndarray:
        key = (K.shape, K.nnz, hash(K.indptr.tobytes()), hash(K.indices[:: max(1, K.nnz // 4096)].tobytes()))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # CHOLMOD warns about the matrix format conversions
            if self._symbolic is None or key != self._pattern_key:
                self._symbolic = _cholmod.analyze(K, mode="auto", ordering_method="default")
                self._pattern_key = key
            factor = self._symbolic.cholesky(K)
        self._factor = factor
        x = factor(b)
        # a numerically singular tangent can factorise and return huge, meaningless values: check
        bnorm = np.linalg.norm(b)
        if not np.all(np.isfinite(x)) or (bnorm > 0 and np.linalg.norm(K @ x - b) > 1e-6 * bnorm):
            raise LinearSolverError(
                "the tangent stiffness is (numerically) singular: the CHOLMOD solution does not satisfy the system; "
                "some part of the model can move freely (missing boundary condition, slack trusses, open contact)"
            )
        return x

    def _preconditioned_gmres(self, K: sp.csc_matrix, b: np.ndarray, rtol: float = 1e-10) -> np.ndarray | None:
        """An unsymmetric tangent that is a symmetric one plus a low-rank coupling (frictional slip:
        d tau / d p at the few slipping nodes) is solved by GMRES preconditioned with the CHOLMOD
        factor of its symmetric part: exact in about rank(coupling) + 1 iterations, each one
        CHOLMOD back-substitution, instead of an LU ~10x slower. None (-> LU) if that fails."""
        Ks = sp.csc_matrix(0.5 * (K + K.T))
        try:
            self._cholmod(Ks, b)  # factorises Ks (kept in self._factor)
        except (LinearSolverError, _cholmod.CholmodNotPositiveDefiniteError):
            return None
        factor = self._factor
        M = spla.LinearOperator(K.shape, matvec=lambda v: factor(v), dtype=float)
        bnorm = np.linalg.norm(b)
        x, info = spla.gmres(K, b, M=M, rtol=rtol, atol=0.0, restart=40, maxiter=3)
        if info != 0 or not np.all(np.isfinite(x)) or np.linalg.norm(K @ x - b) > 1e-8 * max(bnorm, 1e-300):
            return None
        self.last_backend = "cholmod+gmres"
        return x

    def _lu(self, K: sp.csc_matrix, b: np.ndarray) -> np.ndarray:
        try:
            lu = spla.splu(K, permc_spec="COLAMD")
        except RuntimeError as exc:  # "Factor is exactly singular"
            raise LinearSolverError(
                f"the tangent stiffness is singular ({exc}): some part of the model can move freely "
                "(missing boundary condition, a node held by slack trusses only, or a zero-stiffness material)"
            ) from None
        x = lu.solve(b)
        if not np.all(np.isfinite(x)):
            raise LinearSolverError("LU solve returned non-finite values: the tangent is singular")
        self.last_backend = "superlu"
        return x
