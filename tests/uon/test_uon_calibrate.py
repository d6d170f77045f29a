"""Temperature scaling: an over-confident softmax gets T > 1 and a smaller calibration error."""

import numpy as np

from services.uon.calibrate import ece, fit_temperature, nll
from services.uon.pipeline import calibrate


def _overconfident(n=20000, seed=0):
    rng = np.random.default_rng(seed)
    y = rng.integers(0, 3, n)
    logits = rng.normal(0, 1, (n, 3))
    logits[np.arange(n), y] += 1.0  # right about 60 % of the time ...
    logits *= 4.0  # ... but nearly always ~100 % sure
    e = np.exp(logits - logits.max(axis=1, keepdims=True))
    return (e / e.sum(axis=1, keepdims=True)).astype(np.float32), y


def test_fitted_temperature_reduces_nll_and_ece():
    p, y = _overconfident()
    t = fit_temperature(p, y)
    assert 2.5 < t < 6.0  # the logits were sharpened 4 times
    q = calibrate(p.T[:, :, None], t)[:, :, 0].T
    assert nll(p, y, t) < nll(p, y, 1.0)
    assert ece(q, y) < 0.5 * ece(p, y)


def test_calibrated_probabilities_have_near_zero_ece():
    rng = np.random.default_rng(1)
    conf = rng.uniform(0.34, 1.0, 50000)
    y = (rng.random(50000) >= conf).astype(np.int64)  # class 0 is right with probability conf
    p = np.stack([conf, (1 - conf) / 2, (1 - conf) / 2], 1)
    assert ece(p, y) < 0.02
