"""Command-line interface (installed as i2snake.cli)."""
