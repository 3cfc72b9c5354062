"""i2snake: simulator and control stack of the i²Snake robotic platform."""

__version__ = "0.1.0"
__all__ = ["__version__"]
