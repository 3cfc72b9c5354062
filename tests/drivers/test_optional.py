"""Optional driver libraries: a missing one is a one-line error naming the extra."""

from __future__ import annotations

import pytest
from i2snake.drivers import MissingDependency, _optional, require


def test_missing_library_names_the_extra(monkeypatch):
    monkeypatch.setitem(_optional._WHERE, "surely_not_installed_xyz", ("surely-not", "hw"))
    with pytest.raises(MissingDependency) as e:
        require("surely_not_installed_xyz")
    assert (
        str(e.value)
        == "the 'surely-not' package is needed for this driver: pip install 'i2snake[hw]'"
    )


def test_present_library_is_returned():
    assert require("json").dumps([1]) == "[1]"
