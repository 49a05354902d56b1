"""The committed model files are what ``models/generate_models.py`` writes from the tables in
``models/``: a table changed without regenerating leaves the plant on the old numbers."""

import pytest

from shelfpick.models.catalog import item_names
from shelfpick.models.generate_models import MODELS_DIR, humanoid_sdf, item_sdf, shelf_sdf

REGENERATE = "run `python -m shelfpick.models.generate_models` and commit the result"


def test_the_humanoid_sdf_is_generated_from_models_humanoid_py():
    committed = (MODELS_DIR / "humanoid" / "humanoid.sdf").read_text()
    assert committed == humanoid_sdf(), REGENERATE


def test_the_shelf_sdf_is_generated_from_models_shelf_py():
    committed = (MODELS_DIR / "shelf" / "shelf.sdf").read_text()
    assert committed == shelf_sdf(), REGENERATE


@pytest.mark.parametrize("name", item_names())
def test_each_item_sdf_and_mesh_is_generated_from_models_items_py(name):
    text, meshes = item_sdf(name)
    assert (MODELS_DIR / "items" / f"{name}.sdf").read_text() == text, REGENERATE
    for file_name, obj in meshes.items():
        assert (MODELS_DIR / "items" / file_name).read_text() == obj, REGENERATE
