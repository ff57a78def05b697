"""Rendered sequences shared by the flow-range tests (module scope)."""

from __future__ import annotations

import pytest

from calgraph.datasets.flow_synth import make_sequence


@pytest.fixture(scope="module")
def planes():
    return make_sequence("planes", seed=0)


@pytest.fixture(scope="module")
def spheres():
    return make_sequence("spheres", seed=0)


@pytest.fixture(scope="module")
def spheres_spherical():
    return make_sequence("spheres", model="spherical", seed=0)
