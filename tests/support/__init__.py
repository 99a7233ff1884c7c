"""Shared test helpers: vehicle processes, a scripted vehicle, synthetic and recorded logs."""
