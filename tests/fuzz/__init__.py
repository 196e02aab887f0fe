"""Fuzz tests: random and mutated input to every parser at the edges; only documented errors may escape."""
