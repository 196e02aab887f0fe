"""Frozen earlier implementations the equivalence tests compare the present ones with."""
