"""Reliability tests: fault campaigns, line noise and a short soak, through the daemon's emulate wiring in lock-step."""
