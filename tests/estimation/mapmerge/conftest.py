"""Fixtures shared by the map-merge tests."""

import pytest

from calgraph.datasets.mapmerge_synth import make_scene


@pytest.fixture(scope="module")
def noisy_scene():
    return make_scene(1)
