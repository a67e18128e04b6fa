"""Metrics, tables, plots and videos of flights and evaluations."""
