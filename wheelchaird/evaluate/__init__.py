"""Evaluation of runs: metrics from telemetry, the shortest-path reference, reports, plots, calibration.

The `wheelchair-eval` console script (`wheelchaird.evaluate.cli`) is the way in:
`run` drives scenarios in the emulator and reports, `plot` draws one run,
`compare` sets two reports side by side, `calibrate` turns a recording of the
chair standing still into the EKF's noise settings (the paper's eq. 19-20).
Everything here reads the shared file formats (telemetry, maps, scenarios);
only `runner` reaches the emulator, and only through `wheelchaird.emulate`.
"""
