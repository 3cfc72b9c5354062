"""Real-hardware backends and device emulators (installed as i2snake.drivers)."""
