"""Adding spring forces into the accumulator: every entry gets its springs' forces in spring
order, first end before second, whichever way a chunk adds them (CSR matvec or np.add.at)."""

from __future__ import annotations

import numpy as np
import pytest

from pbmsim.engine.forces import incidence
from pbmsim.engine.forces.incidence import ChunkScatter, shared_buffers
from helpers import grid_spring_ends


def _one_by_one(f, a, b, force):
    """The order every backend must reproduce: spring by spring, f[a] −= F then f[b] += F."""
    f = f.copy()
    for s in range(len(a)):
        f[a[s]] -= force[s]
        f[b[s]] += force[s]
    return f


def _scatter(f, a, b, force, plus_at=0, minus_at=None, source_rows=None, signed=False):
    d, k = f.shape[1], len(a)
    minus_at = None if signed else k if minus_at is None else minus_at
    source = np.full((source_rows or 2 * k, d), np.nan)  # what the blocks do not cover must not be read
    scatter = ChunkScatter(a, b, source, plus_at, minus_at, *shared_buffers(k, d))
    scatter.plus_f[...] = force  # +F for the second ends
    if not signed:
        scatter.minus_f[...] = -force  # −F for the first ends
    out = f.copy()
    scatter.add(out.reshape(-1))
    return out, scatter


def _forces(rng, k, d):
    # Magnitudes over many decades, so a different order of additions would change the bits.
    return rng.normal(size=(k, d)) * 10.0 ** rng.integers(-8, 8, size=(k, 1))


@pytest.mark.parametrize("d", [1, 2, 3])
def test_a_chain_numbered_in_order_adds_by_csr_matvec_in_spring_order_to_the_bit(d):
    rng = np.random.default_rng(1)
    a = np.arange(0, 199)
    b = a + 1
    f = rng.normal(size=(200, d))
    force = _forces(rng, len(a), d)
    out, scatter = _scatter(f, a, b, force)
    assert scatter._matvecs is not None  # ends close in numbering: the CSR path
    assert np.array_equal(out, _one_by_one(f, a, b, force))


def test_springs_between_far_apart_particles_add_by_add_at_in_the_same_order_to_the_bit():
    rng = np.random.default_rng(2)
    n, k = 5000, 300
    a, b = rng.integers(0, n, k), rng.integers(0, n, k)
    a[:50] = 7  # many springs sharing an end, on both sides
    b[40:60] = 7
    f = rng.normal(size=(n, 3))
    force = _forces(rng, k, 3)
    out, scatter = _scatter(f, a, b, force)
    assert scatter._matvecs is None  # the rows spanned far outnumber the entries
    assert np.array_equal(out, _one_by_one(f, a, b, force))


def test_without_scipys_kernel_a_cloth_chunk_adds_the_same_bits_by_add_at(monkeypatch):
    rng = np.random.default_rng(3)
    side = 20
    a, b = grid_spring_ends(side, side, both_shears=False)
    f = rng.normal(size=(side * side, 3))
    force = _forces(rng, len(a), 3)
    with_csr, scatter = _scatter(f, a, b, force)
    assert scatter._matvecs is not None
    monkeypatch.setattr(incidence, "_csr_matvecs", lambda: None)
    without, fallback = _scatter(f, a, b, force)
    assert fallback._matvecs is None
    assert np.array_equal(with_csr, without) and np.array_equal(with_csr, _one_by_one(f, a, b, force))


def test_scipys_kernel_loads_without_importing_scipy_sparse():
    import subprocess
    import sys

    probe = (
        "import sys\nfrom pbmsim.engine.forces.incidence import _csr_matvecs\n"
        "assert _csr_matvecs() is not None\nprint('scipy.sparse' in sys.modules, 'scipy' in sys.modules)"
    )
    result = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert result.stdout.split() == ["False", "False"]


@pytest.mark.parametrize("use_csr", [True, False])
def test_forces_read_from_blocks_anywhere_in_a_larger_buffer_add_the_same_bits(monkeypatch, use_csr):
    # The spring law puts +F and −F into dead rows of its gather buffer: apart, and in either order.
    if not use_csr:
        monkeypatch.setattr(incidence, "_csr_matvecs", lambda: None)
    rng = np.random.default_rng(4)
    a = np.arange(0, 99)
    b = a + 1
    f = rng.normal(size=(100, 3))
    force = _forces(rng, len(a), 3)
    k = len(a)
    out, scatter = _scatter(f, a, b, force, plus_at=3 * k + 5, minus_at=k, source_rows=5 * k)
    assert (scatter._matvecs is not None) == use_csr
    assert np.array_equal(out, _one_by_one(f, a, b, force))


@pytest.mark.parametrize("use_csr", [True, False])
def test_a_signed_chunk_adds_minus_its_forces_to_the_first_ends_without_a_minus_block_to_the_bit(
        monkeypatch, use_csr):
    if not use_csr:
        monkeypatch.setattr(incidence, "_csr_matvecs", lambda: None)
    rng = np.random.default_rng(5)
    side = 12
    a, b = grid_spring_ends(side, side, both_shears=False)
    f = rng.normal(size=(side * side, 3))
    force = _forces(rng, len(a), 3)
    force[:5] = 0.0  # and zeros, whose sign must come out as from −F
    out, scatter = _scatter(f, a, b, force, plus_at=len(a), signed=True)
    assert scatter.minus_f is None and (scatter._matvecs is not None) == use_csr
    expected = _one_by_one(f, a, b, force)
    assert np.array_equal(out.view(np.uint64), expected.view(np.uint64))


def test_overlapping_force_blocks_are_refused():
    a, b = np.arange(10), np.arange(1, 11)
    with pytest.raises(ValueError, match="without overlapping"):
        ChunkScatter(a, b, np.empty((100, 3)), 0, 5, *shared_buffers(10, 3))
    with pytest.raises(ValueError, match="without overlapping"):
        ChunkScatter(a, b, np.empty((100, 3)), -5, 20, *shared_buffers(10, 3))
