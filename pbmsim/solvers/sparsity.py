"""The sparsity pattern of an adaptive implicit solver's Jacobian, found by probing the derivative.

The pattern is [[0, I], [C⊗1, C⊗1]] (no ∂a/∂v block when no force reads velocities), C from one
probe: at a randomly perturbed copy of the state (so no coupling vanishes by accident) each
particle is perturbed in turn and coupled to every particle whose acceleration changes (or becomes
non-finite). scipy's finite differences then perturb independent columns together.
"""

from __future__ import annotations

import numpy as np


def probe_pattern(system, fun, t: float, y: np.ndarray):
    """jac_sparsity for ``system`` at (t, y) from per-particle perturbations evaluated with ``fun``
    (n + 1 calls; see the module doc)."""
    import scipy.sparse as sparse

    n, d = system.n_particles, system.space_dim
    half = y.size // 2
    x, v = y[:half], y[half:]
    scale = float(np.abs(x).max()) if x.size else 0.0
    scale = max(scale, float(np.ptp(x)) if x.size else 0.0, 1.0)
    v_scale = max(float(np.abs(v).max()) if v.size else 0.0, scale)
    rng = np.random.default_rng(20240611)
    base = y.copy()
    base[:half] += 1e-3 * scale * rng.standard_normal(half)
    base[half:] += 1e-3 * v_scale * rng.standard_normal(half)
    with np.errstate(all="ignore"):
        f0 = fun(t, base)[half:]
        coupled = np.zeros((n, n), bool)
        for j in range(n):
            probe = base.copy()
            probe[j * d:(j + 1) * d] += 1e-4 * scale
            probe[half + j * d:half + (j + 1) * d] += 1e-4 * v_scale
            f = fun(t, probe)[half:]
            changed = (f != f0) | ~np.isfinite(f)
            coupled[changed.reshape(n, d).any(axis=1), j] = True
    np.fill_diagonal(coupled, True)
    block = sparse.kron(sparse.csr_matrix(coupled), np.ones((d, d)), format="csr")
    identity = sparse.identity(half, format="csr")
    dv_block = block if system.velocity_dependent else None
    pattern = sparse.bmat([[None, identity], [block, dv_block]], format="csc")
    return (pattern != 0).astype(np.int8).tocsc()
