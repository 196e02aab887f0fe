"""`RuleBase.infer` as it was at 7c28927, before it was made lean, for the tests.

Frozen on purpose: `test_fuzzy_equivalence.py` asserts the present inference gives the same
outputs, total strength and rule strengths, bit for bit. Only the method that changed is here.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from wheelchaird import fuzzy
from wheelchaird.fuzzy import Inference


class RuleBase(fuzzy.RuleBase):
    """The inference with the conjunction chosen per term."""

    def infer(self, inputs: Mapping[str, float]) -> Inference:
        mus: list[tuple[float, ...]] = []
        for name, (lo, hi), terms in zip(self._names, self._bounds, self._terms):
            x = float(inputs[name])
            if math.isnan(x):
                return self._stop(0.0, ())
            x = lo if x < lo else hi if x > hi else x
            mus.append(tuple(t(x) for t in terms))
        n_out = len(self.outputs)
        acc = [0.0] * n_out
        total = 0.0
        strengths = []
        product = self.conjunction == "product"
        for ante, cons in self._compiled:
            w = 1.0
            for i, ti in ante:
                m = mus[i][ti]
                w = w * m if product else (m if m < w else w)
                if w == 0.0:
                    break
            strengths.append(w)
            if w > 0.0:
                total += w
                for k in range(n_out):
                    acc[k] += w * cons[k]
        if not total > 0.0:
            return self._stop(0.0, tuple(strengths))
        return Inference({o: acc[k] / total for k, o in enumerate(self.outputs)}, total, tuple(strengths))
