"""Euclidean projection of a joint step onto a set of half-spaces ``{dq : A dq <= b}``:

    dq* = argmin ||dq - dq0||^2   s.t.  A dq <= b

solved by a primal active-set method (Nocedal & Wright, Numerical Optimization, ch. 16.5): the equality-
constrained projection onto the working set W is ``dq = dq0 - A_W^T lam`` with
``(A_W A_W^T) lam = A_W dq0 - b_W``; constraints with ``lam < 0`` leave W, the most violated one joins, until
no constraint is violated. With the few constraints a tick has (walls and collision pairs near the arm) it
converges in a handful of iterations. It removes from the requested motion only what the constraints forbid,
which is what "clear the outward component" (paper 4.2) means for more than one wall at once.
"""

from __future__ import annotations

import numpy as np


def project_onto_halfspaces(dq0: np.ndarray, A: np.ndarray, b: np.ndarray, tol: float = 1e-12,
                            max_iter: int = 20) -> np.ndarray:
    if A.shape[0] == 0:
        return dq0
    work: list[int] = []
    dq = dq0
    for _ in range(max_iter):
        viol = A @ dq - b
        if work:
            viol[work] = -np.inf
        k = int(np.argmax(viol))
        if viol[k] <= tol:
            return dq
        work.append(k)
        while True:
            Aw = A[work]
            G = Aw @ Aw.T + 1e-12 * np.eye(len(work))
            lam = np.linalg.solve(G, Aw @ dq0 - b[work])
            if np.all(lam >= -1e-15) or len(work) == 1:
                lam = np.maximum(lam, 0.0)
                break
            work.pop(int(np.argmin(lam)))
        dq = dq0 - Aw.T @ lam
    return dq
