"""Sparse linear solvers behind one call.

``LinearSolver(backend="auto")`` uses, of what is installed:

- PARDISO (Intel MKL, via pypardiso; FEBio's default solver): LDL^T with Bunch-Kaufman pivoting
  of symmetric tangents, definite or not (on a definite one as fast as a Cholesky), and LU with
  pivoting of unsymmetric ones (consistent friction), each with its symbolic analysis computed
  once per sparsity pattern and reused every Newton iteration. On the 26k-DOF contact tangent of
  benchmarks/bench_contact.py its Cholesky is about 2x CHOLMOD's and its LU costs about 1.5x its
  Cholesky. The symmetric factor is by default computed in single precision and used to
  precondition conjugate gradients in double (``precision="mixed"``, see :class:`LinearSolver`).
- CHOLMOD (SuiteSparse, via scikit-sparse) for symmetric positive-definite tangents, and GMRES
  preconditioned with it for unsymmetric ones;
- SciPy's SuperLU otherwise.

Measured choices are in benchmarks/bench_linear.py and the README.

Example
-------
>>> import scipy.sparse as sp, numpy as np
>>> K = sp.diags([2.0, 3.0]).tocsc()
>>> LinearSolver(precision="double").solve(K, np.array([2.0, 3.0]))
array([1., 1.])
>>> x = LinearSolver().solve(K, np.array([2.0, 3.0]))   # mixed: to 1e-6 of the right-hand side
>>> bool(np.abs(K @ x - [2.0, 3.0]).max() < 1e-6)
True
"""

from __future__ import annotations

import ctypes
import os
import warnings

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from footfe.errors import LinearSolverError

try:  # CHOLMOD needs Debian's libsuitesparse-dev at build time (see .ci/run)
    from sksparse import cholmod as _cholmod
except ImportError:  # pragma: no cover - exercised on machines without SuiteSparse
    _cholmod = None

def _point_pypardiso_at_mkl() -> None:
    """pypardiso looks for MKL's runtime with a recursive glob over the whole environment (1 s at
    every import); MKL's wheel puts it in <prefix>/lib, so it is named there first."""
    import glob
    import sys

    if "PYPARDISO_MKL_RT" not in os.environ:
        found = sorted(glob.glob(os.path.join(sys.prefix, "lib", "libmkl_rt.so*")))
        if found:
            os.environ["PYPARDISO_MKL_RT"] = found[0]


try:  # MKL's wheels exist for x86-64 only (pyproject.toml)
    # MKL's conditional numerical reproducibility, read as MKL loads: without it PARDISO's
    # threads make the same factorisation differ in its last bits from one call to the next
    # (a standard tangent's solutions by up to 1e-5 in single precision, 2e-12 in double), and a
    # push-off's contact path with it (the coarse baseline on one mesh: 71 or 72 iterations, TMF
    # 4107.3 or 4104.7 N). AUTO keeps the processor's own code path: the factorisation took as
    # long (3.58 s against 3.72 s on a standard tangent). A value the user set is left alone
    os.environ.setdefault("MKL_CBWR", "AUTO")
    _point_pypardiso_at_mkl()
    from pypardiso import PyPardisoSolver as _PyPardisoSolver
    from pypardiso.pardiso_wrapper import PyPardisoError as _PyPardisoError
except (ImportError, OSError):  # pragma: no cover - exercised on machines without MKL
    _PyPardisoSolver = None


def coo_sum(mats: list) -> sp.coo_matrix:
    """Sum of sparse matrices with different patterns as one COO with duplicates: no sort and no
    merge (a chain of ``+`` costs O(n_rows) per term, and each CSR conversion a sort, which
    dominated for the foot's 21 contact-pair matrices). Whoever factorises sums the duplicates once.

    >>> import scipy.sparse as sp
    >>> coo_sum([sp.eye(2), sp.coo_matrix(([1.0], ([0], [1])), shape=(2, 2))]).toarray().tolist()
    [[1.0, 1.0], [0.0, 1.0]]
    """
    if len(mats) == 1:
        return mats[0].tocoo()
    coo = [m.tocoo() for m in mats]
    return sp.coo_matrix((np.concatenate([c.data for c in coo]),
                          (np.concatenate([c.row for c in coo]), np.concatenate([c.col for c in coo]))), shape=mats[0].shape)


BACKENDS = ("auto", "pardiso", "cholmod", "superlu")
PRECISIONS = ("mixed", "double")
#: a mixed-precision solution is iterated until ||b - K x|| <= REFINE_TOL ||b||: Newton's direction
#: that exact is an inexact-Newton step whose forcing term is far below every convergence test (the
#: increments end at ||R|| of 1e-3 to 1e-5 of the loads'), so the iterates converge as with an exact
#: solve (Dembo, Eisenstat & Steihaug 1982); it is also _check_solution's bound
REFINE_TOL = 1e-6
#: conjugate-gradient iterations a mixed-precision solve may take before it is redone in double
#: (standard push-off tangents: 1-2 where the single-precision solve's residual is ~4e-4, 7 where
#: it is 0.19, the released first increment, where plain iterative refinement fell 2.2x a step)
CG_MAXITER = 25
#: at most this fraction of a tangent's entries may lie outside the pattern PARDISO analysed and be
#: lumped onto the diagonal of the single-precision factor (LinearSolver, precision="mixed") before the
#: pattern is analysed afresh. Standard push-off (5.2 M entries in the upper triangle): up to 2.4k
#: lumped cost no CG iteration, 3.6k 2-3, 4.5-9.6k 7-14, 17-19k (pad couplings) 3-5, and 27k (a
#: joint's facets renewed) more than CG_MAXITER; coarse: 3.2-3.6k cost 1-3, 6-10k 9-17
LUMP_LIMIT = 0.003
#: a solve on a lumped factor that took this many more CG iterations than the last solve on an
#: unlumped one has the next factorisation analyse its pattern afresh: on the standard foot an
#: analysis costs about 1.0 s, a CG iteration 0.1-0.12 s, and the released tangents take 6-7 CG
#: iterations unlumped, 6-7 with 200-450 entries lumped, 9 with 3.6k, 15 with 4.5k, 22 with 7.6k
LUMP_CG_EXTRA = 4
#: factorisations made in double precision after a single-precision one failed, before it is tried again
DOUBLE_AFTER_FAILURE = 8
_INSTALLED = {"pardiso": _PyPardisoSolver is not None, "cholmod": _cholmod is not None, "superlu": True}


def available_backends() -> list[str]:
    return [b for b in BACKENDS[1:] if _INSTALLED[b]]


def _pattern_key(K: sp.spmatrix) -> tuple:
    return (K.shape, K.nnz, hash(K.indptr.tobytes()), hash(K.indices[:: max(1, K.nnz // 4096)].tobytes()))


class _Pardiso:
    """One PARDISO matrix type (-2: real symmetric indefinite, 11: real unsymmetric) with its
    analysis kept for the sparsity pattern it was made for. PARDISO reads CSR with sorted column
    indices, for type -2 the upper triangle only (diagonal included). ``single``: the
    factorisation in single precision (MKL's iparm(28) = 1, fixed at the analysis; the matrix and
    the vectors cross as float32): :meth:`LinearSolver.solve` iterates on its solutions in double."""

    def __init__(self, mtype: int, single: bool = False) -> None:
        self.mtype = mtype
        self.single = single
        self.dtype = np.float32 if single else np.float64
        self.solver = _PyPardisoSolver(mtype=mtype)
        if mtype == -2:
            # Bunch-Kaufman LDL^T: on an SPD tangent the cost of a Cholesky (standard push-off,
            # 259k equations, double: 4.13 s against 4.10 s; single 2.29 against 2.28), and an
            # indefinite one (a tissue near instability, a bone about to lurch) factorises too,
            # where Cholesky stops at a negative pivot and LU took 7.6 s with twice the fill. MKL's
            # defaults (iparm(1) = 0) add two iterative-refinement steps to every solve, each a
            # further back-substitution, and scale and match (MC64) for small diagonals that a
            # stiffness tangent does not have. Set explicitly: METIS ordering (the parallel one:
            # 0.18 s instead of 0.24 s to analyse the coarse foot's pattern as type 1), no
            # refinement (a solution from perturbed pivots is checked, then redone by LU), the
            # symmetric default perturbation (1e-8), fill and flops reported. The refinement-free
            # solve takes half the time (0.019 s against 0.044 s on the 26k-DOF contact tangent).
            it = self.solver.iparm
            it[:] = 0
            it[0], it[1], it[7], it[9], it[10], it[12], it[17], it[18] = 1, 3, 0, 8, 0, 0, -1, -1
        else:
            # MKL's unsymmetric defaults scale the matrix and permute large entries to the diagonal
            # (iparm(11) = iparm(13) = 1, MC64 matching from the values), for matrices with zero or
            # small diagonals; a stiffness tangent has a dominant diagonal. Without them, and with
            # the parallel nested dissection (iparm(2) = 3), a coarse push-off baseline's analyses
            # took 0.20 s instead of 0.29 s, its solves 0.014 s instead of 0.039 s (the defaults'
            # refinement steps), the factorisations as long (0.32 s), the relative residual as small
            # (3e-12). Refinement runs only after perturbed pivots (iparm(8) = 0; perturbation 1e-13).
            it = self.solver.iparm
            it[:] = 0
            it[0], it[1], it[7], it[9], it[10], it[12], it[17], it[18] = 1, 3, 0, 13, 0, 0, -1, -1
        if single:
            self.solver.iparm[27] = 1
        self.key: tuple | None = None
        self.factored: sp.csr_matrix | None = None  # the matrix of the last factorisation
        self._analysed: tuple | None = None  # (indptr, indices) of the analysed pattern
        self._map: tuple | None = None  # (pattern key, _lumping_map) of the last grown pattern
        self.analyses = 0
        self.lumped = 0  # entries of the last factorised matrix lumped onto the diagonal
        self._upper: tuple | None = None  # (pattern key of K, kept entries, indices, indptr)
        self._index: tuple | None = None  # (pattern key, 1-based int32 indptr and indices) of the last call

    def upper(self, K: sp.csr_matrix) -> sp.csr_matrix:
        """Upper triangle of K, its selection computed once per pattern (scipy's triu costs 20 ms
        per call on a 1M-entry tangent)."""
        key = _pattern_key(K)
        if self._upper is None or self._upper[0] != key:
            rows = np.repeat(np.arange(K.shape[0]), np.diff(K.indptr))
            keep = np.flatnonzero(K.indices >= rows)
            indptr = np.zeros(K.shape[0] + 1, K.indptr.dtype)
            np.cumsum(np.bincount(rows[keep], minlength=K.shape[0]), out=indptr[1:])
            self._upper = (key, keep, K.indices[keep], indptr)
        _, keep, indices, indptr = self._upper
        return sp.csr_matrix((K.data[keep], indices, indptr), shape=K.shape)

    def __call__(self, K: sp.csr_matrix, b: np.ndarray, fresh_analysis: bool = False) -> np.ndarray:
        """Factorise K (its analysis reused while the pattern holds; in single precision also while
        the pattern only grew, see :meth:`_on_analysed_pattern`, unless ``fresh_analysis``) and solve."""
        if not K.has_sorted_indices:
            K = K.sorted_indices()
        A = self.upper(K) if self.mtype == -2 else K
        if not np.diff(A.indptr).all():  # PARDISO crashes (SIGSEGV) on an empty row
            raise LinearSolverError(
                "the tangent stiffness has an empty row: some degree of freedom has no stiffness at all "
                "(a node in no element, or held by nothing but boundary conditions on other DOFs)"
            )
        key = _pattern_key(A)
        self.lumped = 0
        if key != self.key and self.single and not fresh_analysis:
            F = self._on_analysed_pattern(A, key)
            if F is not None:
                A = F
                key = self.key
        if self.single:  # pypardiso passes the arrays' memory on: float32 values for MKL's single precision
            A = sp.csr_matrix((A.data.astype(np.float32), A.indices, A.indptr), shape=A.shape)
        if key != self.key:
            self.release()
            self.solver.set_phase(11)  # ordering and symbolic factorisation
            self._call(A, b.astype(self.dtype), key)
            self.key = key
            self.analyses += 1
            self._analysed = (A.indptr.copy(), A.indices.copy())
            self._map = None
        self.solver.set_phase(22)
        self._call(A, b.astype(self.dtype), key)
        self.factored = A
        return self.resolve(b)

    @property
    def indefinite(self) -> bool:
        """The last LDL^T factorisation had negative pivots (iparm(23), the inertia's negative count)."""
        return self.mtype == -2 and int(self.solver.iparm[22]) > 0

    def _on_analysed_pattern(self, A: sp.csr_matrix, key: tuple) -> sp.csr_matrix | None:
        """A on the analysed pattern, each entry outside it lumped onto its two diagonals (a_ii and
        a_jj += |a_ij|: the difference is positive semi-definite, so the matrix stays SPD and bounds
        A from above); None where A's pattern does not contain the analysed one or too many entries
        (``LUMP_LIMIT``) lie outside it. The preconditioned CG of :meth:`LinearSolver.solve` then
        iterates with A itself: a Newton iteration whose contact couplings grew by a few hundred
        entries (the push-off, in most of its iterations) costs a few CG iterations more instead
        of PARDISO's analysis (about 1.0 s on the standard foot against 2.2 s for its factorisation)."""
        if self._analysed is None:
            return None
        if self._map is None or self._map[0] != key:
            self._map = (key, _lumping_map(self._analysed, A))
        m = self._map[1]
        if m is None:
            return None
        pos, rows, cols, dpos = m
        data = A.data[pos]
        lump = np.abs(A.data[dpos])
        np.add.at(data, rows, lump)  # a few thousand entries: not two bincounts over all 5 M
        np.add.at(data, cols, lump)
        self.lumped = len(dpos)
        return sp.csr_matrix((data, self._analysed[1], self._analysed[0]), shape=A.shape)

    def resolve(self, b: np.ndarray) -> np.ndarray:
        """Solve with the last factorisation (phase 33 only)."""
        self.solver.set_phase(33)
        return self._call(self.factored, np.asarray(b, self.dtype), self.key).astype(np.float64)

    def _call(self, A: sp.csr_matrix, b: np.ndarray, key: tuple) -> np.ndarray:
        """pypardiso's ``_call_pardiso`` with A's index arrays converted to MKL's 1-based int32 once
        per pattern (``key``, :func:`_pattern_key`'s, as the analysis): pypardiso converts both on
        every call, 10 ms on the standard foot's 5.2 M entries against 54 ms for a
        single-precision back-substitution, of which a Newton iteration's conjugate gradients
        make 5-20."""
        c = self._index
        if c is None or c[0] != key:
            c = self._index = (key, (A.indptr + 1).astype(np.int32), (A.indices + 1).astype(np.int32))
        s = self.solver
        x = np.zeros_like(b)
        error = ctypes.c_int32(0)
        i32, real = ctypes.POINTER(ctypes.c_int32), ctypes.POINTER(ctypes.c_double)
        s._mkl_pardiso(s.pt.ctypes.data_as(ctypes.POINTER(s._pt_type[0])), ctypes.byref(ctypes.c_int32(1)),
                       ctypes.byref(ctypes.c_int32(1)), ctypes.byref(ctypes.c_int32(s.mtype)),
                       ctypes.byref(ctypes.c_int32(s.phase)), ctypes.byref(ctypes.c_int32(A.shape[0])),
                       A.data.ctypes.data_as(real), c[1].ctypes.data_as(i32), c[2].ctypes.data_as(i32),
                       s.perm.ctypes.data_as(i32), ctypes.byref(ctypes.c_int32(1 if b.ndim == 1 else b.shape[1])),
                       s.iparm.ctypes.data_as(i32), ctypes.byref(ctypes.c_int32(s.msglvl)),
                       b.ctypes.data_as(real), x.ctypes.data_as(real), ctypes.byref(error))
        if error.value != 0:
            raise _PyPardisoError(error.value)
        return x

    def release(self) -> None:
        if self.key is not None:
            self.solver.set_phase(-1)  # frees MKL's memory for this matrix
            self.solver._call_pardiso(sp.identity(1, format="csr"), np.zeros(1))
            self._index = None
            self.key = None
            self.factored = None
            self._analysed = self._map = None

    def __del__(self) -> None:
        try:
            self.release()
        except Exception:  # pragma: no cover - interpreter shutdown
            pass


class LinearSolver:
    """Solves K x = b for sparse K (n, n). ``backend``: 'auto', 'pardiso', 'cholmod' or 'superlu'.

    ``precision`` (PARDISO's symmetric factor only): 'mixed' factorises a symmetric tangent in
    single precision and solves with conjugate gradients in double, that factorisation the
    preconditioner (:func:`preconditioned_cg`), to ``REFINE_TOL``. Where that fails (CG not
    converging in ``CG_MAXITER``) the same system is factorised in double, and the next
    ``DOUBLE_AFTER_FAILURE`` factorisations stay double, or the next one alone where the tangent
    is indefinite in double as well. A single-precision factor with negative pivots preconditions
    CG like any other (:meth:`_mixed_solve`). A factorisation whose pattern grew a little since
    its analysis keeps that analysis (:meth:`_Pardiso._on_analysed_pattern`). 'double': double
    precision only.
    Measured on standard push-off tangents (259,326 equations, 132 M entries in L in double):
    the single-precision solution's relative residual 2e-4 to 8e-4 before the first increment's
    release (1-2 CG iterations), 1e-3 to 0.19 after it (5-7); the released tangent refactorised
    and solved in 3.07 s mixed (7 CG iterations) against 4.19 s double.

    ``last_backend`` says which factorisation the last solve used; :meth:`resolve` solves another
    right-hand side with it (a quasi-Newton iteration's back-substitution).
    """

    def __init__(self, backend: str = "auto", precision: str = "mixed") -> None:
        if backend not in BACKENDS:
            raise LinearSolverError(f"unknown linear solver backend {backend!r}; choose one of {BACKENDS}")
        if precision not in PRECISIONS:
            raise LinearSolverError(f"unknown linear solver precision {precision!r}; choose one of {PRECISIONS}")
        if backend == "pardiso" and _PyPardisoSolver is None:
            raise LinearSolverError(
                "backend 'pardiso' needs pypardiso and Intel MKL (x86-64): pip install 'pypardiso>=0.4.6,<0.5' "
                "(or use backend='cholmod' or 'superlu')"
            )
        if backend == "cholmod" and _cholmod is None:
            raise LinearSolverError(
                "backend 'cholmod' needs scikit-sparse: apt-get install libsuitesparse-dev libopenblas0-pthread "
                "&& pip install 'scikit-sparse>=0.4.16,<0.5' (or use backend='superlu')"
            )
        self.backend = backend
        self.precision = precision
        self._double_left = 0  # factorisations left in double precision after a mixed one failed
        self.mixed_failures = 0  # single-precision factorisations that fell back to double
        self.lumping_failures = 0  # lumped single-precision factors (see _Pardiso) that CG could not use
        self._reanalyse = False  # the next mixed factorisation analyses its pattern afresh
        self._cg_unlumped = 0  # CG iterations of the last mixed solve on an unlumped factor
        self._symbolic = None
        self._pattern_key: tuple | None = None
        self._pardiso: dict[tuple[int, bool], _Pardiso] = {}
        self.last_backend = ""
        self._resolve = None  # (b, rtol) -> x with the last factorisation

    def resolve(self, b: np.ndarray, rtol: float = REFINE_TOL) -> np.ndarray:
        """x = K^-1 b with the K of the last :meth:`solve` (its factorisation reused); ``rtol``: the
        relative residual the mixed-precision solve refines to (a direct one is exact already)."""
        if self._resolve is None:
            raise LinearSolverError("resolve() before any solve(): there is no factorisation to reuse")
        x = self._resolve(b, rtol)
        if not np.all(np.isfinite(x)):
            raise LinearSolverError("the reused factorisation returned non-finite values")
        return x

    def solve(self, K: sp.spmatrix, b: np.ndarray, symmetric: bool = True, rtol: float = REFINE_TOL) -> np.ndarray:
        """x with K x = b. ``rtol``: the relative residual ||b - K x|| / ||b|| a mixed-precision
        solve iterates to (a factorisation in double is exact to rounding whatever it is); Newton's
        iterations pass their forcing term (SolverOptions.linear_rtol)."""
        K = sp.csc_matrix(K)
        self._resolve = None
        if K.shape[0] == 0:
            self._resolve = lambda r, tol: np.zeros_like(r)
            return np.zeros_like(b)
        if self.backend == "pardiso" or (self.backend == "auto" and _PyPardisoSolver is not None):
            return self._pardiso_solve(K, b, symmetric, rtol=rtol)
        if not symmetric and self.backend in ("auto", "cholmod") and _cholmod is not None:
            x = self._preconditioned_gmres(K, b)
            if x is not None:
                return x
        use_cholmod = symmetric and (self.backend == "cholmod" or (self.backend == "auto" and _cholmod is not None))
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

    def _handle(self, mtype: int, single: bool = False) -> _Pardiso:
        key = (mtype, single)
        if key not in self._pardiso:
            other = self._pardiso.pop((mtype, not single), None)
            if other is not None:  # one symmetric factor in memory at a time (standard: 1.3 GB in double)
                other.release()
            self._pardiso[key] = _Pardiso(mtype, single)
        return self._pardiso[key]

    def _mixed_solve(self, K: sp.csc_matrix, Kr: sp.csr_matrix, b: np.ndarray,
                     rtol: float = REFINE_TOL) -> np.ndarray | None:
        """Single-precision LDL^T preconditioning CG in double; None where CG fails (then double).
        A factor with negative pivots preconditions CG too: CG runs on M^-1 K, whose eigenvalues
        lie near 1 while the single-precision M is close to K, whatever K's inertia (on a coarse
        push-off tangent with one negative eigenvalue, -2.77 N/mm, CG from the single-precision
        solution, 8.5e-3, reached 5e-5 in one iteration and 1e-10 in five), and where M is not,
        the solution is checked against the system like any other. Before session 29 such a
        factor went straight to double: 16 of a standard run's 119 factorisations, 7.4 s each
        against 3-4 s in single."""
        solver = self._handle(-2, single=True)
        x = None
        calls = [0]

        def precondition(r: np.ndarray) -> np.ndarray:
            calls[0] += 1
            return solver.resolve(r)

        for fresh in (self._reanalyse, True):
            try:
                x0 = solver(Kr, b, fresh_analysis=fresh)
                x = preconditioned_cg(K, b, x0, precondition, tol=rtol)
            except _PyPardisoError as exc:
                if exc.value != -4:
                    raise _pardiso_failure(exc) from None
            if x is not None or not solver.lumped or solver.indefinite:
                break  # (a lumped factor bounds K from above: K is indefinite if it is)
            self.lumping_failures += 1  # the lumped factor was too rough (or singular): the pattern itself
        self._reanalyse = bool(solver.lumped) and calls[0] > self._cg_unlumped + LUMP_CG_EXTRA
        if not solver.lumped:
            self._cg_unlumped = calls[0]
        if x is None:
            return None
        self.last_backend = "pardiso-mixed"

        def resolve(r: np.ndarray, tol: float) -> np.ndarray:
            y = preconditioned_cg(K, r, solver.resolve(r), solver.resolve, tol=tol)
            return y if y is not None else self._pardiso_solve(K, r, True, mixed=False)

        self._resolve = resolve
        return x

    def _pardiso_solve(self, K: sp.csc_matrix, b: np.ndarray, symmetric: bool, mixed: bool = True,
                       rtol: float = REFINE_TOL) -> np.ndarray:
        """LDL^T (Bunch-Kaufman) for a symmetric tangent (mixed precision first, see the class); LU
        with pivoting when it is unsymmetric, or where LDL^T's perturbed pivots (a numerically
        singular tangent) left a solution that does not satisfy the system."""
        Kr = K.T.tocsr() if symmetric else K.tocsr()  # a symmetric K's CSC arrays read as CSR are K
        single_failed = False
        if symmetric and mixed and self.precision == "mixed":
            if self._double_left == 0:
                x = self._mixed_solve(K, Kr, b, rtol)
                if x is not None:
                    return x
                single_failed = True
            else:
                self._double_left -= 1
        for mtype in ((-2, 11) if symmetric else (11,)):
            solver = self._handle(mtype)
            try:
                x = solver(Kr, b)
            except _PyPardisoError as exc:
                if mtype == -2 and exc.value == -4:
                    continue
                raise _pardiso_failure(exc) from None
            if mtype == -2:
                try:
                    _check_solution(K, x, b, "PARDISO")
                except LinearSolverError:
                    continue
                if single_failed and solver.indefinite:
                    # CG could not use the single-precision factor of a tangent indefinite in
                    # double too: as a rule, nor the next one's (the standard push-off's
                    # indefinite tangents came in runs of 1-10)
                    self._double_left = max(self._double_left, 1)
                elif single_failed:
                    # double precision held what single did not: the next few stay double
                    self._double_left = DOUBLE_AFTER_FAILURE
                    self.mixed_failures += 1
            else:
                _check_solution(K, x, b, "PARDISO")
            self.last_backend = "pardiso" if mtype == -2 else "pardiso-lu"
            self._resolve = lambda r, tol: solver.resolve(r)
            return x
        raise AssertionError("unreachable")  # pragma: no cover

    def _cholmod(self, K: sp.csc_matrix, b: np.ndarray) -> np.ndarray:
        key = _pattern_key(K)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # CHOLMOD warns about the matrix format conversions
            if self._symbolic is None or key != self._pattern_key:
                self._symbolic = _cholmod.analyze(K, mode="auto", ordering_method="default")
                self._pattern_key = key
            factor = self._symbolic.cholesky(K)
        self._factor = factor
        x = factor(b)
        _check_solution(K, x, b, "CHOLMOD")
        self._resolve = lambda r, tol: factor(r)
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
        self._resolve = lambda r, tol: spla.gmres(K, r, M=M, rtol=rtol, atol=0.0, restart=40, maxiter=3)[0]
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
        self._resolve = lambda r, tol: lu.solve(r)
        return x


def _lumping_map(analysed: tuple, A: sp.csr_matrix):
    """Where the entries of the analysed CSR pattern (indptr, indices) sit in A's (sorted, upper
    triangle, diagonal first in each row), and A's entries outside it: (positions in A.data of the
    analysed entries, the analysed positions of the outside entries' row and column diagonals,
    their positions in A.data); None if A's pattern does not contain the analysed one or more than
    ``LUMP_LIMIT`` of A's entries lie outside it."""
    indptr0, indices0 = analysed
    n = len(indptr0) - 1
    if A.shape[0] != n or A.nnz < len(indices0) or A.nnz - len(indices0) > LUMP_LIMIT * A.nnz:
        return None
    c0, c1 = np.diff(indptr0), np.diff(A.indptr)
    if np.any(c1 < c0):
        return None
    changed = np.flatnonzero(c1 != c0)
    rows0 = np.repeat(np.arange(n), c0)
    pos = np.arange(len(indices0)) + (A.indptr[:-1] - indptr0[:-1])[rows0]
    outside = np.zeros(0, np.int64)
    if len(changed):
        # the grown rows, entry by entry (a few hundred of the ~250k): A's keys, the analysed keys
        sel0 = _ranges(indptr0[changed], c0[changed])
        sel1 = _ranges(A.indptr[changed], c1[changed])
        k0 = rows0[sel0].astype(np.int64) * n + indices0[sel0]
        r1 = np.repeat(changed, c1[changed])
        k1 = r1.astype(np.int64) * n + A.indices[sel1]
        at = np.searchsorted(k1, k0)
        if np.any(at >= len(k1)) or np.any(k1[np.minimum(at, len(k1) - 1)] != k0):
            return None
        pos[sel0] = sel1[at]
        inside = np.zeros(len(k1), bool)
        inside[at] = True
        outside = sel1[~inside]
    if not np.array_equal(A.indices[pos], indices0):
        return None
    rows1 = np.repeat(np.arange(n), c1)[outside] if len(outside) else outside
    cols1 = A.indices[outside].astype(np.int64)
    d_r, d_c = indptr0[rows1], indptr0[cols1]
    if np.any(rows1 == cols1) or np.any(indices0[d_r] != rows1) or np.any(indices0[d_c] != cols1):
        return None  # a diagonal entry new or missing: nothing to lump onto
    return pos, d_r, d_c, outside


def _ranges(starts: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """The index ranges [starts[i], starts[i] + counts[i]) one after another.

    >>> _ranges(np.array([5, 0]), np.array([2, 3])).tolist()
    [5, 6, 0, 1, 2]
    """
    ends = np.cumsum(counts)
    return np.arange(ends[-1] if len(ends) else 0) - np.repeat(ends - counts - starts, counts)


def _pardiso_failure(exc) -> LinearSolverError:
    return LinearSolverError(f"PARDISO failed with error {exc.value} (MKL's PARDISO error codes: -2 out of memory, "
                             "-4 zero pivot)")


def preconditioned_cg(K: sp.spmatrix, b: np.ndarray, x0: np.ndarray, precondition, tol: float = REFINE_TOL,
                      maxiter: int = CG_MAXITER) -> np.ndarray | None:
    """x with ||b - K x|| <= tol ||b|| for symmetric positive-definite K (or an indefinite K whose
    preconditioner is close to it, see LinearSolver._mixed_solve), by conjugate gradients
    (SciPy's) from ``x0``, ``precondition`` (r -> ~K^-1 r: a single-precision factor) the
    preconditioner; None if CG does not get there in ``maxiter`` iterations. With an accurate
    preconditioner this is mixed-precision iterative refinement that a few ill-conditioned modes
    cannot stall (CG deflates them): on a standard push-off tangent whose single-precision solve
    left 0.19 of the right-hand side, plain refinement fell 2.2x a step, CG reached 1e-6 in 7.

    >>> import numpy as np, scipy.sparse as sp
    >>> K = sp.csc_matrix(np.array([[4.0, 1.0], [1.0, 3.0]]))
    >>> jacobi = lambda r: r / np.array([4.0, 3.0])      # a rough inverse as the preconditioner
    >>> x = preconditioned_cg(K, np.array([1.0, 2.0]), np.zeros(2), jacobi, tol=1e-12)
    >>> np.allclose(K @ x, [1.0, 2.0], rtol=0, atol=1e-11)
    True
    """
    bnorm = float(np.linalg.norm(b))
    if not np.all(np.isfinite(x0)):
        return None
    M = spla.LinearOperator(K.shape, matvec=precondition, dtype=np.float64)
    # (CG returns x0 at once where its residual is within tol already)
    x, info = spla.cg(K, b, x0=x0, rtol=tol, atol=0.0, M=M, maxiter=maxiter)
    ok = info == 0 and np.all(np.isfinite(x)) and float(np.linalg.norm(b - K @ x)) <= tol * bnorm
    return x if ok else None


def _check_solution(K: sp.spmatrix, x: np.ndarray, b: np.ndarray, who: str) -> None:
    """A numerically singular tangent can factorise (perturbed pivots) and return huge,
    meaningless values: the solution must satisfy the system."""
    bnorm = np.linalg.norm(b)
    if not np.all(np.isfinite(x)) or (bnorm > 0 and np.linalg.norm(K @ x - b) > 1e-6 * bnorm):
        raise LinearSolverError(
            f"the tangent stiffness is (numerically) singular: the {who} solution does not satisfy the system; "
            "some part of the model can move freely (missing boundary condition, slack trusses, open contact)"
        )
