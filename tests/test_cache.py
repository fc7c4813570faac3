"""The one cache of fitted models and kernels (eqscan/_cache.py) is keyed by what they are
built from, not by object identity: equal fits share kernels, a float32 copy or a model
without a table hash does not, and load_aero returns the cached fit."""

import dataclasses

import jax
import jax.numpy as jnp

from eqscan._cache import fit_key
from eqscan.config.schema import AeroSettings
from eqscan.scan.grid import make_block_fn
from eqscan.study import cached_problem, load_aero


def _to32(tree):
    return jax.tree_util.tree_map(lambda x: jnp.asarray(x, jnp.float32), tree)


def test_equal_fits_share_kernels_whatever_the_object(aero):
    twin = dataclasses.replace(aero)                  # another object, same tables and fit
    assert twin is not aero and fit_key(twin) == fit_key(aero)
    assert make_block_fn(twin) is make_block_fn(aero)
    assert load_aero(AeroSettings())[1] is aero       # the conftest fit is the cached one


def test_a_float32_copy_and_a_hashless_model_get_their_own_kernels(aero, aircraft):
    assert make_block_fn(_to32(aero)) is not make_block_fn(aero)
    bare = dataclasses.replace(aero, table_hash="")
    assert fit_key(bare) is None
    assert make_block_fn(bare) is not make_block_fn(bare)     # not cached at all
    assert cached_problem(aero, aircraft) is cached_problem(dataclasses.replace(aero), aircraft)
    other = dataclasses.replace(aircraft, x_cg=aircraft.x_cg + 0.01)
    assert cached_problem(aero, other) is not cached_problem(aero, aircraft)
