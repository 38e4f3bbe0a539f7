"""Benchmarks: each module has ``main() -> dict`` that prints its figures; ``python -m bench`` runs them all."""
