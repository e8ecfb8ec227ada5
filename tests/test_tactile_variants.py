"""The one registry of tactile observation variants, and every module's variant table being a view of it."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from vibeact import tactile

# Widths worked by hand: 4 fingers x the observed slots of (b, m, e).
EXPECTED = {"none": 0, "onset": 4, "onset+slip": 8, "full": 12, "dense": 12, "dense+smoother": 12}


def test_registry_entries():
    reg = tactile.TACTILE_VARIANT_REGISTRY
    assert {n: v.width for n, v in reg.items()} == EXPECTED
    assert all(v.form in tactile.VARIANTS for v in reg.values())
    assert tactile.estimable_variants() == ("none", "onset", "onset+slip", "full")
    # onset+slip observes b and e of every finger: components 0, 2, 3, 5, ...
    assert np.flatnonzero(tactile.observation_mask("onset+slip")).tolist() == [0, 2, 3, 5, 6, 8, 9, 11]
    with pytest.raises(ValueError, match="expected one of"):
        tactile.tactile_variant("bogus")


def test_every_module_table_is_a_view_of_the_registry():
    from vibeact.deploy.loop import estimated_variant_error
    from vibeact.deploy.runtime import VARIANT_OF_DIM
    from vibeact.envs import TACTILE_VARIANTS as ENV_VARIANTS
    from vibeact.envs.observation import STREAM_FORM
    from vibeact.policy.ppo import TACTILE_VARIANTS as PPO_VARIANTS

    reg = tactile.TACTILE_VARIANT_REGISTRY
    assert {n: v.width for n, v in reg.items()} == PPO_VARIANTS
    assert tuple(reg) == ENV_VARIANTS
    assert {n: v.form for n, v in reg.items()} == STREAM_FORM
    assert {n: v.observed for n, v in reg.items()} == tactile.OBSERVATION_VARIANTS
    assert VARIANT_OF_DIM == {0: "none", 4: "onset", 8: "onset+slip", 12: "full"}
    for name, v in reg.items():
        assert (estimated_variant_error(name) is None) == v.estimable


def test_no_other_module_spells_out_variant_names():
    # a quoted "onset+slip" (a variant name only, never a stream form) outside tactile.py is a second table
    root = Path(tactile.__file__).parent
    pattern = re.compile(r"""["']onset\+slip["']""")
    found = [f"{p.relative_to(root)}:{i}" for p in root.rglob("*.py") if p.name != "tactile.py"
             for i, line in enumerate(p.read_text().splitlines(), 1) if pattern.search(line)]
    assert found == []
