"""Recordings of runs: MCAP files with JSON-schema channels, readable in Foxglove."""
