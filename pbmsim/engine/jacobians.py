"""Force Jacobians K = ∂f/∂x [N/m] and D = ∂f/∂v [N·s/m] as sparse matrices on a fixed pattern.

``JacobianAssembler(system)`` looks at the force types the scene has, once, and builds the
sparsity pattern (CSR, N×N with N = n·d, rows and columns in the state's particle-major order)
and the index maps that scatter per-force d×d blocks into it. ``fill(t, x, v)`` then only
computes block values and sums them into the preallocated ``data`` arrays with one ``bincount``
each: no COO→CSR conversion per step. K and D share one pattern (``indptr``/``indices`` are the
same objects), so M − hD − h²K is one vector operation on ``data``.

Per force type (dx = x_a − x_b, l = |dx|, n = dx/l, dv = v_a − v_b, P = nnᵀ, HARD_CASES §2.1):

* gravity, uniform and wind fields: 0 (they read neither x nor v);
* drag: D = −k I per particle;
* springs with rest length r > 0, the exact derivative of the law in ``forces/spring.py``:
  ∂f_a/∂x_a = −ks [P + (1 − r/l)(I − P)] − (kd/l) [(n·dv)(I − 2P) + n dvᵀ],
  ∂f_a/∂v_a = −kd P, and ∂f_a/∂·_b = ∂f_b/∂·_a = −∂f_a/∂·_a, ∂f_b/∂·_b = +∂f_a/∂·_a;
  zero blocks where the ends coincide (l ≤ ``length_epsilon``), as the force is zero there;
* springs with r = 0 (the linear form): K = −ks I, D = −kd I per block, constant;
* mouse springs (zero rest length to a moving target): K = −ks I, D = −kd I on the particle;
* other fields (radial, vortex, expressions): central finite differences of each field entry,
  the fallback for laws without a hand-written derivative. A field's force on a particle reads
  only that particle's x and v (true of every kind), so its Jacobian is block-diagonal and all
  particles of an entry are perturbed at once: 2d law evaluations for K, 2d more for D when the
  entry reads velocities.

``definite=True`` (the implicit solve, Baraff & Witkin 1998) returns symmetric negative
semidefinite matrices, so that M − hD − h²K is symmetric positive definite and conjugate
gradients apply: the compressive transverse factor (1 − r/l) is clamped to ≥ 0 (Choi & Ko 2002),
the spring-damping part of ∂f/∂x is dropped (its n dvᵀ part is asymmetric, and the symmetric rest
(n·dv)(I − 2P) is indefinite — eigenvalues ±kd|n·dv|/l — so keeping it would break definiteness
too), and each field block is replaced by the negative part of its symmetric part (by Jacobi
rotations in plain arithmetic, not LAPACK: the same bits on every CPU). The dropped parts still
act through the force itself; an approximate Jacobian keeps backward Euler first order.
``definite=False`` gives the exact Jacobian (for tests and for Radau/BDF via ``system_jacobian``).

Rows and columns of nailed particles are zero: a nail's x and v never change, so nothing it
would multiply is ever non-zero. The full diagonal is always in the pattern (with zeros where no
force puts a value) so that a mass can be added to it.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from pbmsim.engine.forces.base import row_dot

#: Field kinds whose law reads neither positions nor velocities: their Jacobian is zero.
_CONSTANT_FIELDS = {"field:uniform", "field:wind"}
#: Central-difference step relative to max(1, |x|): ε^(1/3) balances truncation and round-off.
#: The value of ``eps ** (1.0 / 3.0)`` written out: a pow call may round differently per CPU.
_FD_STEP = 6.055454452393343e-06


class JacobianAssembler:
    """Sparse ∂f/∂x and ∂f/∂v of a ``ParticleSystem``'s forces on a pattern fixed at build time."""

    def __init__(self, system):
        self.system = system
        n, d = system.n_particles, system.space_dim
        self.n_particles, self.space_dim, self.size = n, d, n * d
        self._free = ~system.particle_fixed
        self._springs = None
        self._linear = None
        self._drag = None
        self._mouse = None
        self._fields = []
        kinds = [f.kind for f in system.forces if not f.kind.startswith("field:")]
        if len(kinds) != len(set(kinds)):
            # The builder makes one object per force type; the maps below rely on it.
            raise NotImplementedError(f"more than one force object of a type among {kinds}")
        for force in system.forces:
            if force.kind == "spring":
                self._springs = force if len(force.spring_a) else None
                self._linear = force if len(force.linear_a) else None
            elif force.kind == "drag":
                self._drag = force
            elif force.kind == "mouse":
                self._mouse = force
            elif force.kind.startswith("field:"):
                if force.kind not in _CONSTANT_FIELDS:
                    self._fields.append(force)
            elif force.kind != "gravity":
                # A zero Jacobian would silently make an implicit solve explicit in this force.
                raise NotImplementedError(f"no Jacobian for the force type '{force.kind}'")
        self._build_pattern()
        self._build_scatter()
        self._build_constants()
        # The two matrices handed out by ``fill``; their data arrays are overwritten each call.
        self.K = sp.csr_matrix((np.zeros(self.nnz), self.indices, self.indptr), shape=(self.size,) * 2)
        self.D = sp.csr_matrix((np.zeros(self.nnz), self.indices, self.indptr), shape=(self.size,) * 2)
        # One pattern for both (scipy may copy index arrays it is given, so share them after).
        self.indices, self.indptr = self.K.indices, self.K.indptr
        self.D.indices, self.D.indptr = self.indices, self.indptr
        self.K.has_sorted_indices = self.D.has_sorted_indices = True

    # -- the pattern, built once ----------------------------------------------------------------

    def _pair_lists(self):
        """Particle index pairs (row, column) of every off-diagonal block a spring touches."""
        rows, cols = [], []
        for a, b in self._spring_ends():
            both = self._free[a] & self._free[b]
            rows += [a[both], b[both]]
            cols += [b[both], a[both]]
        return rows, cols

    def _spring_ends(self):
        ends = []
        if self._springs is not None:
            ends.append((self._springs.spring_a, self._springs.spring_b))
        if self._linear is not None:
            ends.append((self._linear.linear_a, self._linear.linear_b))
        return ends

    def _build_pattern(self) -> None:
        n, d = self.n_particles, self.space_dim
        everyone = np.arange(n, dtype=np.int64)
        rows, cols = self._pair_lists()
        block_row = np.concatenate([everyone, *rows]).astype(np.int64)
        block_col = np.concatenate([everyone, *cols]).astype(np.int64)
        #: Sorted keys row·n + col of the distinct d×d blocks; a block's number is its rank here.
        self._block_keys = np.unique(block_row * n + block_col)
        br, bc = np.divmod(self._block_keys, n)
        ii, jj = np.divmod(np.arange(d * d), d)
        entry_row = (br[:, None] * d + ii).ravel()
        entry_col = (bc[:, None] * d + jj).ravel()
        order = np.argsort(entry_row * self.size + entry_col, kind="stable")
        #: data position of entry (block, i, j), shape (blocks, d, d).
        self._block_pos = np.empty(order.size, np.int64)
        self._block_pos[order] = np.arange(order.size)
        self._block_pos = self._block_pos.reshape(-1, d, d)
        self.nnz = order.size
        self.indices = entry_col[order].astype(np.int32 if self.size < 2**31 else np.int64)
        counts = np.bincount(entry_row, minlength=self.size)
        self.indptr = np.concatenate([[0], np.cumsum(counts)]).astype(self.indices.dtype)
        diagonal_blocks = self._blocks(everyone, everyone)
        #: data positions of the diagonal entries, shape (n, d).
        self.diagonal_pos = self._block_pos[diagonal_blocks][:, np.arange(d), np.arange(d)]
        #: data positions of each particle's diagonal d×d block, shape (n, d, d).
        self._particle_block_pos = self._block_pos[diagonal_blocks]

    def _blocks(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        return np.searchsorted(self._block_keys, rows.astype(np.int64) * self.n_particles + cols)

    def _scatter_map(self, a: np.ndarray, b: np.ndarray):
        """The sparse assembly matrix S (nnz × m·d²) with data += S @ J.ravel() adding per-spring
        blocks J (m, d, d): +J into blocks aa and bb, −J into ab and ba; blocks in a nail's row
        or column are left out. One CSR product costs less than gathering the blocks and
        scattering them with bincount: it reads J once, in the pattern's own order."""
        d2 = self.space_dim**2
        own = np.arange(d2)
        sources, targets, signs = [], [], []
        for (rows, cols), sign in zip(((a, a), (b, b), (a, b), (b, a)), (1.0, 1.0, -1.0, -1.0)):
            keep = self._free[rows] & self._free[cols]
            springs = np.flatnonzero(keep)
            sources.append((springs[:, None] * d2 + own).ravel())
            targets.append(self._block_pos[self._blocks(rows[keep], cols[keep])].reshape(-1, d2).ravel())
            signs.append(np.full(sources[-1].size, sign))
        return sp.csr_matrix(
            (np.concatenate(signs), (np.concatenate(targets), np.concatenate(sources))), shape=(self.nnz, len(a) * d2)
        )

    def _build_scatter(self) -> None:
        self._law_map = None
        if self._springs is not None:
            self._law_map = self._scatter_map(self._springs.spring_a, self._springs.spring_b)

    def _add_blocks(self, data: np.ndarray, blocks: np.ndarray, scatter) -> None:
        data += scatter @ blocks.reshape(-1)

    def _build_constants(self) -> None:
        """The parts that never change: linear springs (K, D) and drag (D)."""
        d = self.space_dim
        self._k_const = np.zeros(self.nnz)
        self._d_const = np.zeros(self.nnz)
        eye = np.eye(d)
        if self._linear is not None:
            s = self._linear
            scatter = self._scatter_map(s.linear_a, s.linear_b)
            self._add_blocks(self._k_const, -s.linear_ks[:, :, None] * eye, scatter)
            self._add_blocks(self._d_const, -s.linear_kd[:, :, None] * eye, scatter)
        if self._drag is not None:
            k = np.where(self._free, self._drag.k[:, 0], 0.0)
            np.add.at(self._d_const, self.diagonal_pos, -k[:, None] * np.ones(d))
        if self._mouse is not None:
            # f = −ks (x − p(t)) − kd (v − ṗ(t)): the moving target does not enter the derivative.
            m = self._mouse
            free = self._free[m.index]
            pos = self.diagonal_pos[m.index[free]]
            np.add.at(self._k_const, pos, -m.ks[free] * np.ones(d))
            np.add.at(self._d_const, pos, -m.kd[free] * np.ones(d))

    # -- per call ------------------------------------------------------------------------------

    def fill(self, t: float, x: np.ndarray, v: np.ndarray, *, definite: bool = True):
        """(K, D) at time ``t`` [s], positions ``x`` [m] and velocities ``v`` [m/s], shape (n, d).

        Returns the assembler's own two CSR matrices with their ``data`` overwritten: the same
        objects (and the same ``indptr``/``indices``) on every call, so copy to keep values."""
        K, D = self.K.data, self.D.data
        if self._springs is not None:
            k_blocks, d_blocks = self._law_blocks(x, v, definite=definite)
            np.add(self._k_const, self._law_map @ k_blocks.reshape(-1), out=K)
            np.add(self._d_const, self._law_map @ d_blocks.reshape(-1), out=D)
        else:
            K[:] = self._k_const
            D[:] = self._d_const
        for force in self._fields:
            for entry in force.entries:
                self._add_field(t, x, v, entry, definite=definite)
        return self.K, self.D

    def _law_blocks(self, x, v, *, definite: bool):
        """Per-spring ∂f_a/∂x_a and ∂f_a/∂v_a, shape (m, d, d), for the law's springs (r > 0)."""
        s = self._springs
        d = self.space_dim
        dx = np.take(x, s.spring_a, axis=0) - np.take(x, s.spring_b, axis=0)
        dv = np.take(v, s.spring_a, axis=0) - np.take(v, s.spring_b, axis=0)
        length = np.sqrt(row_dot(dx, dx))
        apart = length > s.length_epsilon
        inv_length = np.divide(1.0, length, out=np.zeros_like(length), where=apart)
        n = dx * inv_length[:, None]
        P = n[:, :, None] * n[:, None, :]
        eye = np.eye(d)
        transverse = np.where(apart, 1.0 - s.spring_rest * inv_length, 0.0)
        if definite:
            transverse = np.maximum(transverse, 0.0)  # compressed: no positive eigenvalues
        ks = np.where(apart, s.spring_ks, 0.0)
        kd = np.where(apart, s.spring_kd, 0.0)
        # −ks[P + c(I − P)] = −ks c I − ks (1 − c) P
        k_blocks = (-ks * transverse)[:, None, None] * eye + (-ks * (1.0 - transverse))[:, None, None] * P
        if not definite:
            rate = kd * inv_length
            along = row_dot(n, dv)
            k_blocks -= (rate * along)[:, None, None] * (eye - 2.0 * P)
            k_blocks -= rate[:, None, None] * (n[:, :, None] * dv[:, None, :])
        d_blocks = -kd[:, None, None] * P
        return k_blocks, d_blocks

    def _add_field(self, t, x, v, entry, *, definite: bool) -> None:
        index = entry.index
        xs = x if index is None else np.take(x, index, axis=0)
        vs = v if index is None else np.take(v, index, axis=0)
        pos = self._particle_block_pos if index is None else self._particle_block_pos[index]
        free = self._free if index is None else self._free[index]
        k_blocks = _central_blocks(lambda xp: entry.force(t, xp, vs), xs)
        self._put_field(self.K.data, k_blocks, pos, free, definite=definite)
        if entry.velocity_dependent:
            d_blocks = _central_blocks(lambda vp: entry.force(t, xs, vp), vs)
            self._put_field(self.D.data, d_blocks, pos, free, definite=definite)

    @staticmethod
    def _put_field(data, blocks, pos, free, *, definite: bool) -> None:
        if definite:
            blocks = _negative_part(blocks)
        blocks = blocks * free[:, None, None]
        # One entry holds each particle once, so its block positions are distinct.
        data[pos] += blocks

    # -- the first-order Jacobian for scipy's stiff integrators --------------------------------

    def system_jacobian(self, t: float, y: np.ndarray):
        """J = ∂(dy/dt)/∂y = [[0, I], [M⁻¹K, M⁻¹D]] (CSC, exact), for Radau and BDF's ``jac``.

        M⁻¹ is 0 on a nail's rows, and its columns are zero too (see the module docstring)."""
        x, v = self.system.split(y)
        K, D = self.fill(t, x, v, definite=False)
        inv_mass = sp.diags(np.repeat(self.system.particle_inv_mass, self.space_dim))
        identity = sp.identity(self.size, format="csr")
        return sp.bmat([[None, identity], [inv_mass @ K, inv_mass @ D]], format="csc")


def _central_blocks(law, z: np.ndarray) -> np.ndarray:
    """Per-row d×d Jacobians of a row-wise ``law(z)`` (m, d) by central differences."""
    m, d = z.shape
    blocks = np.empty((m, d, d))
    step = _FD_STEP * np.maximum(1.0, np.abs(z))
    for k in range(d):
        zp, zm = z.copy(), z.copy()
        zp[:, k] += step[:, k]
        zm[:, k] -= step[:, k]
        # The step actually taken, after rounding of z ± step.
        width = zp[:, k] - zm[:, k]
        blocks[:, :, k] = (np.asarray(law(zp)) - np.asarray(law(zm))) / width[:, None]
    return blocks


def _negative_part(blocks: np.ndarray) -> np.ndarray:
    """The negative semidefinite part of each block's symmetric part (positive eigenvalues → 0),
    blocks (m, d, d). Cyclic Jacobi rotations in + − × ÷ and sqrt only, so the same bits on every
    CPU (LAPACK's eigh and BLAS products pick kernels per CPU); one rotation is exact for d = 2."""
    m, d, _ = blocks.shape
    sym = 0.5 * (blocks + np.swapaxes(blocks, 1, 2))
    # a[i][j] (i ≤ j): the upper triangle being diagonalized; v[i][j]: the eigenvectors so far.
    a = [[sym[:, i, j].copy() for j in range(d)] for i in range(d)]
    v = [[np.full(m, float(i == j)) for j in range(d)] for i in range(d)]
    pairs = [(p, q) for p in range(d) for q in range(p + 1, d)]
    for _ in range(1 if d == 2 else _JACOBI_SWEEPS):
        for p, q in pairs:
            _rotate(a, v, p, q)
    w = [np.minimum(a[k][k], 0.0) for k in range(d)]
    part = np.empty_like(sym)
    for i in range(d):
        for j in range(i, d):
            # w_k (v_ik v_jk) is the same product for (i, j) and (j, i): exactly symmetric.
            total = w[0] * (v[i][0] * v[j][0])
            for k in range(1, d):
                total = total + w[k] * (v[i][k] * v[j][k])
            part[:, i, j] = part[:, j, i] = total
    return part


#: Cyclic Jacobi sweeps for 3×3 blocks. Convergence is quadratic: four take random and nearly
#: degenerate blocks to an off-diagonal below 1e-19 of their largest entry; six leave a margin.
_JACOBI_SWEEPS = 6


def _rotate(a: list, v: list, p: int, q: int) -> None:
    """One Jacobi rotation (Numerical Recipes §11.1) that zeroes a[p][q] of every block, in place."""
    apq = a[p][q]
    diff = a[q][q] - a[p][p]
    # t = tan of the angle, the smaller root of t² + t·diff/apq − 1 = 0 written without dividing
    # by apq (0 when apq = 0: no rotation).
    size = np.abs(diff) + np.sqrt(diff * diff + 4.0 * apq * apq)
    t = np.divide(2.0 * apq, size, out=np.zeros_like(apq), where=size > 0.0)
    t = np.where(diff < 0.0, -t, t)
    c = 1.0 / np.sqrt(t * t + 1.0)
    s = t * c
    a[p][p] = a[p][p] - t * apq
    a[q][q] = a[q][q] + t * apq
    a[p][q] = np.zeros_like(apq)
    for r in range(len(a)):
        if r != p and r != q:
            (i, j), (k, l) = sorted((r, p)), sorted((r, q))
            arp, arq = a[i][j], a[k][l]
            a[i][j] = c * arp - s * arq
            a[k][l] = s * arp + c * arq
    for row in v:
        vp, vq = row[p], row[q]
        row[p] = c * vp - s * vq
        row[q] = s * vp + c * vq
