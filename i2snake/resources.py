"""Where the installed data lives: ``assets/`` and ``scenes/`` are found here and nowhere else.

They install as the package-data packages ``i2snake.assets`` and ``i2snake.scenes`` (see
``pyproject.toml``), so the same paths work from a checkout, an editable install and a plain
``pip install .``, from any working directory.  ``I2SNAKE_ASSETS`` and ``I2SNAKE_SCENES``
override them.
"""

from __future__ import annotations

import os
from importlib.resources import files
from pathlib import Path


def assets_dir() -> Path:
    """The directory holding URDFs, meshes and the default platform configuration."""
    override = os.environ.get("I2SNAKE_ASSETS")
    return Path(override) if override else Path(str(files("i2snake.assets")))


def scenes_dir() -> Path:
    """The directory holding the shipped scene YAML files."""
    override = os.environ.get("I2SNAKE_SCENES")
    return Path(override) if override else Path(str(files("i2snake.scenes")))


def scenarios_dir() -> Path:
    """The directory holding the shipped headless scenarios and their scripts."""
    override = os.environ.get("I2SNAKE_SCENARIOS")
    return Path(override) if override else Path(str(files("i2snake.scenarios")))


def default_platform_config() -> Path:
    """The platform configuration used when none is given: ``assets/config/platform.yaml``."""
    return assets_dir() / "config" / "platform.yaml"


def synthetic_ft_calibration() -> Path:
    """The ATI ``.cal`` of the emulated Mini40 (made-up numbers in ATI's layout, not a real
    sensor's): what the emulators' F/T sensor is calibrated by where a file names none."""
    return assets_dir() / "calibration" / "ATI_synthetic_Mini40.cal"


def iiwa_urdf() -> Path:
    """The vendored LBR iiwa 14 R820 description (see ``assets/iiwa14/SOURCE.md``)."""
    return assets_dir() / "iiwa14" / "model.urdf"
