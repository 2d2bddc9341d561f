"""Pressure projection with variable density: ``div(dt / rho grad p) = div u*`` on the MAC grid.

The unknowns are the pressures of the fluid (non-solid) cells. A fluid face between two fluid
cells couples them with weight ``1 / (rho_face h^2)``; an open face couples its cell to a known
ghost pressure; fixed faces (walls, solids, inlets) add nothing (Neumann). The matrix is
symmetric positive (semi-)definite; small systems (2D scenes) are factorised directly (sparse
LU), larger ones solved by conjugate gradients preconditioned with a
classical (Ruge-Stuben) algebraic multigrid hierarchy from pyamg, which is deterministic (no
random vectors). The hierarchy is rebuilt on request (the solver does it at every frame start,
so a resumed run continues identically) or when CG needs many iterations. A closed domain
(no open face) has a singular matrix; its right-hand side is made compatible (mean removed).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from vfbubbles.solvers.grid import kernels as k
from vfbubbles.solvers.grid.domain import Domain

REBUILD_ITERATIONS = 60  # CG iterations above which the preconditioner is rebuilt
DIRECT_MAX_CELLS = 8000  # up to this many unknowns a sparse LU factorisation is faster


def _pyamg():
    try:
        import pyamg
    except ImportError:  # pragma: no cover - pyamg is a dependency of the grid solver
        raise ImportError("the grid solver needs pyamg: pip install pyamg") from None
    return pyamg


@dataclass
class SolveInfo:
    """Outcome of one pressure solve.

    Attributes:
        iterations: CG iterations.
        residual: Final relative residual ``|b - A p| / |b|``.
        rebuilt: Whether the multigrid hierarchy was (re)built for this solve.
    """

    iterations: int
    residual: float
    rebuilt: bool


class PressureSolver:
    """Assembles and solves the projection's pressure equation for one ``Domain``.

    Args:
        domain: The geometry (solids and face kinds never change during a run).
        rtol: Relative residual at which CG stops.
        maxiter: Most CG iterations.
    """

    def __init__(self, domain: Domain, rtol: float, maxiter: int) -> None:
        self.domain = domain
        self.rtol = rtol
        self.maxiter = maxiter
        shape = domain.shape
        fluid = ~domain.cell_solid.reshape(-1)
        self.n = int(fluid.sum())
        cell_id = np.full(fluid.size, -1, dtype=np.int64)
        cell_id[fluid] = np.arange(self.n)
        self.cell_id = cell_id.reshape(shape)
        self.fluid_flat = np.flatnonzero(fluid)
        # Interior fluid faces: (axis, flat face index, lo cell id, hi cell id).
        self.inner: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        self.open: list[tuple[np.ndarray, np.ndarray]] = []
        for a in range(3):
            kind = domain.face_kind[a]
            n = shape[a]
            idx = np.moveaxis(np.arange(kind.size).reshape(kind.shape), a, 0)
            kind_m = np.moveaxis(kind, a, 0)
            ids = np.moveaxis(self.cell_id, a, 0)
            inner_f = idx[1:n][kind_m[1:n] == k.FACE_FLUID]
            lo = ids[0 : n - 1][kind_m[1:n] == k.FACE_FLUID]
            hi = ids[1:n][kind_m[1:n] == k.FACE_FLUID]
            self.inner.append((inner_f, lo, hi))
            of, oc = [], []
            for m, cell in ((0, 0), (n, n - 1)):
                sel = kind_m[m] == k.FACE_OPEN
                of.append(idx[m][sel])
                oc.append(ids[cell][sel])
            self.open.append((np.concatenate(of), np.concatenate(oc)))
        self.has_open = any(len(o[0]) for o in self.open)
        lo_all = np.concatenate([t[1] for t in self.inner])
        hi_all = np.concatenate([t[2] for t in self.inner])
        diag = np.arange(self.n)
        rows = np.concatenate([lo_all, hi_all, diag])
        cols = np.concatenate([hi_all, lo_all, diag])
        labels = np.arange(rows.size, dtype=np.float64)
        pattern = sp.csr_matrix((labels, (rows, cols)), shape=(self.n, self.n))
        pattern.sort_indices()
        self._perm = pattern.data.astype(np.int64)
        self._indices = pattern.indices.copy()
        self._indptr = pattern.indptr.copy()
        self._n_inner = lo_all.size
        self._ml = None

    def invalidate(self) -> None:
        """Rebuild the multigrid hierarchy at the next solve."""
        self._ml = None

    def matrix(self, face_rho: list[np.ndarray]) -> sp.csr_matrix:
        """The pressure matrix for face densities ``face_rho`` (per axis, kg/m^3)."""
        h = self.domain.h
        w_inner = np.concatenate(
            [1.0 / (face_rho[a].reshape(-1)[self.inner[a][0]] * h[a] ** 2) for a in range(3)]
        )
        diag = np.zeros(self.n)
        lo_all = np.concatenate([t[1] for t in self.inner])
        hi_all = np.concatenate([t[2] for t in self.inner])
        np.add.at(diag, lo_all, w_inner)
        np.add.at(diag, hi_all, w_inner)
        for a in range(3):
            f, c = self.open[a]
            if len(f):
                np.add.at(diag, c, 1.0 / (face_rho[a].reshape(-1)[f] * h[a] ** 2))
        values = np.concatenate([-w_inner, -w_inner, diag])
        return sp.csr_matrix(
            (values[self._perm], self._indices, self._indptr), shape=(self.n, self.n)
        )

    def solve(
        self,
        cell_div: np.ndarray,
        face_rho: list[np.ndarray],
        face_pghost: list[np.ndarray],
        dt: float,
        cell_p0: np.ndarray,
    ) -> tuple[np.ndarray, SolveInfo]:
        """Pressure (Pa, (nx, ny, nz), 0 in solids) that makes the corrected velocity solenoidal.

        Args:
            cell_div: Divergence of the predicted velocity, (nx, ny, nz) 1/s.
            face_rho: Face densities per axis, kg/m^3.
            face_pghost: Ghost pressures of open faces per axis, Pa.
            dt: Time step, s.
            cell_p0: Initial guess, (nx, ny, nz) Pa (the previous pressure).
        """
        A = self.matrix(face_rho)
        b = -cell_div.reshape(-1)[self.fluid_flat] / dt
        h = self.domain.h
        for a in range(3):
            f, c = self.open[a]
            if len(f):
                w = 1.0 / (face_rho[a].reshape(-1)[f] * h[a] ** 2)
                np.add.at(b, c, w * face_pghost[a].reshape(-1)[f])
        if not self.has_open:
            b = b - b.mean()
        x0 = cell_p0.reshape(-1)[self.fluid_flat].copy()
        bnorm = float(np.sqrt(k.dot(b, b)))
        rebuilt = False
        if bnorm == 0.0:
            x = np.zeros(self.n)
            return self._cells(x), SolveInfo(0, 0.0, False)
        if self.n <= DIRECT_MAX_CELLS:
            x = spla.splu(A.tocsc()).solve(b)
            res = float(np.linalg.norm(b - A @ x)) / bnorm
            return self._cells(x), SolveInfo(1, res, True)
        for attempt in range(2):
            if self._ml is None:
                self._ml = _pyamg().ruge_stuben_solver(A, max_coarse=50)
                rebuilt = True
            x, iters, rel = self._pcg(A, b, x0, bnorm)
            if (rel <= self.rtol and iters <= REBUILD_ITERATIONS) or rebuilt or attempt == 1:
                break
            self._ml = None  # a stale hierarchy: rebuild on the current matrix and solve again
        if iters > REBUILD_ITERATIONS:
            self._ml = None
        res = float(np.sqrt(k.dot(b - A @ x, b - A @ x))) / bnorm
        return self._cells(x), SolveInfo(iters, res, rebuilt)

    def _vcycle(self, level: int, b: np.ndarray) -> np.ndarray:
        """One V-cycle of the hierarchy on ``A_level x = b`` from x = 0 (the preconditioner)."""
        lv = self._ml.levels
        A = lv[level].A
        if level == len(lv) - 1:
            return np.asarray(self._ml.coarse_solver(A, b)).reshape(-1)
        x = np.zeros_like(b)
        lv[level].presmoother(A, x, b)
        r = b - A @ x
        x += lv[level].P @ self._vcycle(level + 1, lv[level].R @ r)
        lv[level].postsmoother(A, x, b)
        return x

    def _pcg(
        self, A: sp.csr_matrix, b: np.ndarray, x0: np.ndarray, bnorm: float
    ) -> tuple[np.ndarray, int, float]:
        """Preconditioned conjugate gradients (serial dot products: no BLAS threads)."""
        x = x0.copy()
        r = b - A @ x
        rr = k.dot(r, r)
        tol2 = (self.rtol * bnorm) ** 2
        if rr <= tol2:
            return x, 0, float(np.sqrt(rr)) / bnorm
        z = self._vcycle(0, r)
        p = z.copy()
        rz = k.dot(r, z)
        it = 0
        while it < self.maxiter:
            it += 1
            q = A @ p
            alpha = rz / k.dot(p, q)
            rr = k.axpy_pair(x, p, r, q, alpha)
            if rr <= tol2:
                break
            z = self._vcycle(0, r)
            rz_new = k.dot(r, z)
            k.xpby(z, rz_new / rz, p)
            rz = rz_new
        return x, it, float(np.sqrt(rr)) / bnorm

    def _cells(self, x: np.ndarray) -> np.ndarray:
        p = np.zeros(self.domain.cell_solid.size)
        p[self.fluid_flat] = x
        return p.reshape(self.domain.shape)
