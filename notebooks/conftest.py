"""pytest with nbmake (`python -m pytest -m integration --nbmake notebooks`) runs each notebook
here top to bottom on a Jupyter kernel, on its quick settings; they belong to the integration
set (pyproject.toml), so the default `python -m pytest` leaves them out."""

import pytest


def pytest_collection_modifyitems(items):
    for item in items:
        if item.path.suffix == ".ipynb":
            item.add_marker(pytest.mark.integration)
