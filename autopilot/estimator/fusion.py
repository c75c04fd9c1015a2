"""The estimator's measurement update: a group of scalar measurements, gated together, fused in one batch.

A row is ``(H, innovation, noise variance)`` with H as sparse ``(state index,
coefficient)`` pairs; the noises are independent (R diagonal).  The group is
rejected whole if any innovation exceeds ``gate_sd`` standard deviations of its
own S.  Fused in one batch, K = P H^T S^-1, which with a diagonal R equals fusing
the rows one after the other (and costs half as much in numpy).  Pure: the
filter (:mod:`autopilot.estimator.ekf`) applies the correction it returns.

>>> import numpy as np
>>> ok, ratio, P, dx = fuse_rows(np.eye(2), [(((0, 1.0),), 0.5, 1.0)], gate_sd=5.0)
>>> ok, ratio, P.tolist(), dx.tolist()
(True, 0.005, [[0.5, 0.0], [0.0, 1.0]], [0.25, 0.0])
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

#: One scalar measurement: H as (index, coefficient) pairs, the innovation, the noise variance.
Row = tuple[tuple[tuple[int, float], ...], float, float]


def fuse_rows(P: np.ndarray, rows: Sequence[Row], gate_sd: float) -> tuple[bool, float, np.ndarray, np.ndarray]:
    """(accepted, worst test ratio, the updated covariance, the error-state correction).

    Rejected (a test ratio above 1): the covariance is ``P`` itself and the correction zero.
    """
    m = len(rows)
    if m == 1:  # one row (baro, heading): no matrices to build
        h, y1, r1 = rows[0]
        pht1 = P[:, h[0][0]] * h[0][1]
        for i, ci in h[1:]:
            pht1 = pht1 + P[:, i] * ci
        s1 = r1 + sum(ci * float(pht1[i]) for i, ci in h)
        ratio = y1 * y1 / (gate_sd * gate_sd * s1)
        if ratio > 1.0:
            return False, ratio, P, np.zeros(P.shape[0])
        k1 = pht1 / s1
        return True, ratio, P - np.outer(k1, pht1), k1 * y1
    n = P.shape[0]
    H = np.zeros((m, n))
    y = np.empty(m)
    r = np.empty(m)
    for k, (h, yk, rk) in enumerate(rows):
        for i, ci in h:
            H[k, i] = ci
        y[k] = yk
        r[k] = rk
    pht = P @ H.T
    S = H @ pht
    S[np.diag_indices(m)] += r
    worst = float(np.max(y * y / (gate_sd * gate_sd * np.diagonal(S))))
    if worst > 1.0:
        return False, worst, P, np.zeros(n)
    K = np.linalg.solve(S, pht.T).T
    return True, worst, P - K @ pht.T, K @ y
