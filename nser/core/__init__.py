"""Shared infrastructure: errors, atomic I/O, the Hydra job pattern."""
