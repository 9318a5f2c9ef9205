"""Block-banded Gauss-Newton systems of second-order-Markov trajectories.

A trajectory q_0..q_T (q_0 fixed) with terms that couple at most three consecutive configurations
has a Hessian whose (t, s) blocks vanish for |t − s| > 2: block bandwidth 2, scalar lower bandwidth
3n − 1.  We accumulate the lower blocks ``H[t, t-k]`` (k = 0, 1, 2) and solve with LAPACK's banded
Cholesky (scipy.linalg.cholesky_banded / cho_solve_banded) in O(T n³), never densely.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
from scipy.linalg import LinAlgError, cho_solve_banded, cholesky_banded

__all__ = ["BlockSystem", "BandedIndex"]


class BandedIndex:
    """Maps the lower blocks of a (T × T blocks of n × n) matrix to LAPACK lower banded storage."""

    def __init__(self, n_steps: int, n_joints: int) -> None:
        self.n_steps = n_steps
        self.n_joints = n_joints
        n = n_joints
        self.bandwidth = 3 * n - 1
        dim = n_steps * n
        src, dst = [], []
        # Entry (t, k, i, j) of the block array sits at row t*n+i, column (t-k)*n+j.
        blocks = np.arange(n_steps * 3 * n * n).reshape(n_steps, 3, n, n)
        for k in range(3):
            for i in range(n):
                for j in range(n):
                    d = k * n + i - j
                    if d < 0 or d > self.bandwidth:
                        continue
                    t = np.arange(k, n_steps)
                    col = (t - k) * n + j
                    src.append(blocks[t, k, i, j])
                    dst.append(d * dim + col)
        self._src = np.concatenate(src)
        self._dst = np.concatenate(dst)
        self.shape = (self.bandwidth + 1, dim)
        # The lower triangles of the diagonal blocks alone, from a (T, n, n) array.
        diag = np.arange(n_steps * n * n).reshape(n_steps, n, n)
        rows, cols = np.tril_indices(n)
        t = np.arange(n_steps)[:, None]
        self._diag_src = diag[:, rows, cols].reshape(-1)
        self._diag_dst = ((rows - cols)[None, :] * dim + t * n + cols[None, :]).reshape(-1)
        # The blocks (t, t−1), t = 1..T−1, from a (T, n, n) array whose row 0 is ignored: entry
        # (t, i, j) sits at row t n + i, column (t − 1) n + j, i.e. band row n + i − j.
        sub = np.arange(n_steps * n * n).reshape(n_steps, n, n)
        row_i, col_j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
        steps = np.arange(1, n_steps)[:, None, None]
        self._sub_src = sub[1:].reshape(-1)
        self._sub_dst = ((n + row_i - col_j)[None] * dim + (steps - 1) * n + col_j[None]).reshape(-1)

    def to_banded(self, blocks: np.ndarray) -> np.ndarray:
        """(T, 3, n, n) lower blocks -> (3n, T n) lower banded storage."""
        banded = np.zeros(self.shape)
        banded.flat[self._dst] = blocks.reshape(-1)[self._src]
        return banded

    def add_diagonal_blocks(self, banded: np.ndarray, blocks: np.ndarray) -> None:
        """Add (T, n, n) symmetric diagonal blocks to lower banded storage in place."""
        banded.flat[self._diag_dst] += blocks.reshape(-1)[self._diag_src]

    def add_subdiagonal_blocks(self, banded: np.ndarray, blocks: np.ndarray) -> None:
        """Add (T, n, n) blocks (t, t−1) to lower banded storage in place (row 0: no block, ignored)."""
        banded.flat[self._sub_dst] += blocks.reshape(-1)[self._sub_src]


class BlockSystem:
    """Gradient and Gauss-Newton Hessian of a scalar objective over q_0..q_T, accumulated by terms.

    Arrays cover t = 0..T; rows for the fixed q_0 are dropped when solving.
    ``grad`` is (T+1, n); ``blocks[t, k]`` is the Hessian block (t, t−k), (T+1, 3, n, n).
    """

    def __init__(self, n_steps: int, n_joints: int, *, blocks: np.ndarray | None = None) -> None:
        self.grad = np.zeros((n_steps + 1, n_joints))
        self.blocks = np.zeros((n_steps + 1, 3, n_joints, n_joints)) if blocks is None else blocks
        self._banded: tuple[BandedIndex, float, np.ndarray] | None = None  # see solve()

    def add_residuals(
        self, rows: np.ndarray, residual: np.ndarray, jacobians: Sequence[tuple[int, np.ndarray]]
    ) -> None:
        """Add Σ‖r‖² for residuals r_s (S, m) that depend on q_{rows[s]+offset}.

        ``jacobians`` lists (offset, J) with J (S, m, n) = ∂r_s / ∂q_{rows[s]+offset}; offsets must
        lie within a window of three steps.  ``rows`` must be unique (no repeated time index).
        """
        self._banded = None
        r_row = residual[:, None, :]
        for offset, jac in jacobians:
            self.grad[rows + offset] += 2.0 * (r_row @ jac)[:, 0]
        # Lower storage keeps block (hi, lo) of each pair; its transpose (lo, hi) is implied.
        for a, (off_a, jac_a) in enumerate(jacobians):
            for off_b, jac_b in jacobians[a:]:
                (hi, j_hi), (lo, j_lo) = sorted(((off_a, jac_a), (off_b, jac_b)), key=lambda p: -p[0])
                self.blocks[rows + hi, hi - lo] += 2.0 * (j_hi.transpose(0, 2, 1) @ j_lo)

    def add_diagonal(self, grad: np.ndarray, hess_diag: np.ndarray) -> None:
        """Add a separable term: gradient (T+1, n) and Hessian diagonal (T+1, n)."""
        self._banded = None
        self.grad += grad
        idx = np.arange(self.grad.shape[1])
        self.blocks[:, 0, idx, idx] += hess_diag

    def solve(
        self,
        index: BandedIndex,
        damping: float,
        *,
        extra_grad: np.ndarray | None = None,
        extra_diagonal_blocks: np.ndarray | None = None,
        extra_subdiagonal_blocks: np.ndarray | None = None,
    ) -> np.ndarray | None:
        """Newton step −H⁻¹ g over q_1..q_T with Levenberg damping; ``None`` if H is not PD.

        ``blocks`` must not be written directly between solves (``add_*`` reset the cache).

        ``extra_grad`` (T+1, n) and ``extra_diagonal_blocks`` (T+1, n, n) are added for this solve
        only (the augmented-Lagrangian terms, which change with the multipliers), and so are
        ``extra_subdiagonal_blocks`` (T+1, n, n), the blocks (t, t−1) (constraints between steps).
        """
        # Row 0 is the fixed q_0; blocks coupling to it fall outside BandedIndex (t − k < 0).
        # The damped objective part is assembled once per (index, damping) and reused: the
        # optimizer re-solves with other constraint blocks at the same damping.
        cached = self._banded
        if cached is None or cached[0] is not index or cached[1] != damping:
            banded = index.to_banded(self.blocks[1:])
            banded[0] += damping
            self._banded = cached = (index, damping, banded)
        banded = cached[2]
        grad = self.grad[1:] if extra_grad is None else self.grad[1:] + extra_grad[1:]
        if extra_diagonal_blocks is not None or extra_subdiagonal_blocks is not None:
            banded = banded.copy()
        if extra_diagonal_blocks is not None:
            index.add_diagonal_blocks(banded, extra_diagonal_blocks[1:])
        if extra_subdiagonal_blocks is not None:
            index.add_subdiagonal_blocks(banded, extra_subdiagonal_blocks[1:])
        n = self.grad.shape[-1]
        try:
            factor = cholesky_banded(banded, lower=True, check_finite=False)
        except (LinAlgError, ValueError):
            return None
        step: np.ndarray = cho_solve_banded((factor, True), -grad.reshape(-1), check_finite=False)
        return step.reshape(-1, n)
