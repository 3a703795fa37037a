"""The phantom generator against its own definitions, voxel by voxel, on small crops."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from sitegen.phantoms import make


@pytest.mark.parametrize("vox,seed", [((8.0, 8.0, 8.0), 0), ((8.0, 6.0, 4.0), 5)])
def test_packed_cells_follows_its_definition(vox, seed):
    """Every voxel belongs to its nearest seed's cell, unless its distance to the bisector plane of
    its two nearest seeds is below half that pair's gap, where it is ECS (the recipe's docstring).
    Computed here one voxel at a time from the truth the phantom records (seeds, pair gaps)."""
    shape = (14, 11, 9)
    ph = make("packed_cells", n_cells=7, size_nm=[n * v for n, v in zip(shape, vox)],
              voxel_nm=list(vox), gap_nm=30.0, gap_log_sd=0.5, seed=seed)
    assert ph.cells.shape == shape
    seeds = np.asarray(ph.truth["seeds_nm"])
    pair = ph.truth["pair_gap_nm"]
    n_ecs = 0
    for idx in itertools.product(*map(range, shape)):
        p = (np.asarray(idx) + 0.5) * np.asarray(vox)
        d2 = ((seeds - p) ** 2).sum(axis=1)
        a, b = np.argsort(d2, kind="stable")[:2]
        plane = (d2[b] - d2[a]) / (2 * np.linalg.norm(seeds[a] - seeds[b]))
        width = pair[f"{min(a, b) + 1}-{max(a, b) + 1}"]
        in_gap = plane < width / 2
        n_ecs += in_gap
        assert ph.ecs[idx] == in_gap, idx
        assert ph.cells[idx] == (0 if in_gap else a + 1), idx
    assert 0 < n_ecs < ph.cells.size   # both kinds of voxel are exercised


@pytest.mark.parametrize("given", ["8", " 8 ", "8x8x8", "8,8,8", 8, (8, 8, 8)])
def test_a_voxel_size_is_read_from_every_spelling_the_docstring_names(given):
    """One number, as a number or a string, is all three axes; a 'z,y,x' or '8x4x4' string and
    a 3-sequence give each axis (a one-number string was refused)."""
    assert make("slabs", voxel_nm=given).voxel_size_nm == (8.0, 8.0, 8.0)
    assert make("slabs", voxel_nm="8x4x4").voxel_size_nm == (8.0, 4.0, 4.0)
