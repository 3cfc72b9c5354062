"""Teleoperation: the pedal modes, the master mapping and the scripted inputs (pure)."""
