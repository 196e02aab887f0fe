"""Cross-check the exported FLL rule bases against fuzzylite, an independent TSK engine.

pyfuzzylite pins numpy < 2, so it is kept out of the project's environments;
run this in a venv of its own:

    python3 -m venv /tmp/fl && /tmp/fl/bin/pip install -q -e . pyfuzzylite
    /tmp/fl/bin/python benchmarks/crosscheck_fuzzylite.py

It prints, for each rule base, the largest difference between fuzzylite's
output and ours over random inputs, and exits non-zero above 1e-9.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

import fuzzylite as fl
from wheelchaird.fuzzy import load_rulebase, to_fll

ROOT = Path(__file__).resolve().parent.parent


def worst_difference(which: str, samples: int = 2000, seed: int = 4) -> float:
    rb = load_rulebase(ROOT / "config" / "fuzzy" / f"{which}.toml")
    engine = fl.FllImporter().from_string(to_fll(rb))
    rng = np.random.default_rng(seed)
    worst = 0.0
    for _ in range(samples):
        values = {}
        for var in engine.input_variables:
            lo, hi = (-math.pi, math.pi) if var.name == "phi" else (-0.5, 4.0)
            values[var.name] = float(rng.uniform(lo, hi))
            var.value = values[var.name]
        engine.process()
        ours = rb.evaluate(values)
        for ov in engine.output_variables:
            worst = max(worst, abs(float(np.asarray(ov.value).item()) - ours[ov.name]))
    return worst


def main() -> int:
    bad = False
    for which in ("avoid", "seek"):
        diff = worst_difference(which)
        print(f"{which}: fuzzylite {fl.__version__} vs wheelchaird, max |difference| = {diff:.3g}")
        bad |= diff > 1e-9
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
