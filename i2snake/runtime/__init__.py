"""The multi-rate runtime that wires backends to the pure core."""
