"""Tests of wheelchaird.evaluate: metrics, planner, reports, calibration, plots."""
