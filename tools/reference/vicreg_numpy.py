#!/usr/bin/env python3
"""Independent NumPy VICReg loss on a tiny fixed batch, for `crates/pacer-baselines/tests`.

The batch is defined by formula (no random numbers), N = 5 samples of D = 4 dimensions:
    za[n, d] = sin(1.3 n + 0.7 d) + 0.1 d
    zb[n, d] = cos(0.9 n - 0.4 d) * 0.8
The loss follows the authors' reference implementation (facebookresearch/vicreg,
main_vicreg.py), in float64:
    inv  = mean((za - zb)^2)
    std  = sqrt(var(z, axis=0, ddof=1) + 1e-4)
    var  = mean(relu(1 - std_a)) / 2 + mean(relu(1 - std_b)) / 2
    cov  = off_diagonal(cov_a)^2.sum() / D + off_diagonal(cov_b)^2.sum() / D,
           cov_z = (z - mean)^T (z - mean) / (N - 1)
    loss = 25 inv + 25 var + 1 cov

Run from the repository root (needs only numpy):
    python3 tools/reference/vicreg_numpy.py
and paste the printed values into crates/pacer-baselines/tests/baselines/vicreg.rs.
"""
import numpy as np

N, D = 5, 4
n = np.arange(N)[:, None].astype(np.float64)
d = np.arange(D)[None, :].astype(np.float64)
za = np.sin(1.3 * n + 0.7 * d) + 0.1 * d
zb = np.cos(0.9 * n - 0.4 * d) * 0.8

inv = np.mean((za - zb) ** 2)


def std_term(z):
    std = np.sqrt(z.var(axis=0, ddof=1) + 1e-4)
    return np.mean(np.maximum(0.0, 1.0 - std))


def cov_term(z):
    c = z - z.mean(axis=0)
    cov = c.T @ c / (N - 1)
    off = cov - np.diag(np.diag(cov))
    return (off ** 2).sum() / D


var = std_term(za) / 2 + std_term(zb) / 2
cov = cov_term(za) + cov_term(zb)
loss = 25 * inv + 25 * var + cov
print(f"invariance {inv:.12f}")
print(f"variance   {var:.12f}")
print(f"covariance {cov:.12f}")
print(f"loss       {loss:.12f}")
