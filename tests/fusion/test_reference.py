"""The vectorised cues against a plain per-stixel loop written straight from eqs. 3, 5 and 6."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from services.common.stixels import make_columns
from services.fusion import core

H, W = 24, 40


def reference(cols, probs, disp, slant):
    pu, eo, ef = [], [], []
    for i in range(len(cols["u"])):
        u0, u1 = cols["u"][i], min(cols["u"][i] + cols["width"][i], W)
        v0, v1 = cols["v_top"][i], min(cols["v_bottom"][i], H - 1)
        box = probs[:, v0:v1 + 1, u0:u1]
        pu.append(float((box[1] + box[2]).mean()))
        rows, ds = [], []
        for r in range(v0, v1 + 1):
            line = disp[r, u0:u1]
            line = line[line > 0]
            if line.size:
                rows.append(r)
                ds.append(line.mean())
        if len(rows) < 2:
            eo.append(np.nan)
            ef.append(np.nan)
            continue
        rows, ds = np.array(rows, float), np.array(ds)
        dm, rc = ds.mean(), rows.mean()
        eo.append(np.abs(ds - dm).mean())
        ef.append(np.abs(ds - (dm + slant * (rows - rc))).mean())
    return np.array(pu), np.array(eo), np.array(ef)


stixel = st.tuples(st.integers(0, W - 1), st.integers(1, W), st.integers(0, H - 1), st.integers(0, H))


@settings(max_examples=80, deadline=None)
@given(st.lists(stixel, min_size=1, max_size=12), st.integers(0, 2**31 - 1), st.floats(0.05, 0.5))
def test_vectorised_cues_match_the_loop(rects, seed, slant):
    rng = np.random.default_rng(seed)
    probs = rng.dirichlet([1, 1, 1], size=(H, W)).astype(np.float32).transpose(2, 0, 1).copy()
    disp = rng.uniform(1, 30, (H, W)).astype(np.float32)
    disp[rng.random((H, W)) < 0.3] = 0.0
    u, w, t, dh = (np.array(x) for x in zip(*rects))
    cols = make_columns(len(rects), u=u, width=w, v_top=t, v_bottom=np.minimum(t + dh, H + 3))
    pu, eo, ef = reference(cols, probs, disp, slant)
    got_pu = core.p_uon(cols, probs)
    got_eo, got_ef, _ = core.disparity_energies(cols, disp, slant)
    np.testing.assert_allclose(got_pu, pu, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(got_eo, eo, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(got_ef, ef, rtol=1e-5, atol=1e-5)


def test_both_summation_paths_are_exercised():
    # many full-width stixels: the cumulative-sum path; one narrow stixel: the gather path
    probs = np.random.default_rng(1).dirichlet([1, 1, 1], size=(H, W)).astype(np.float32).transpose(2, 0, 1).copy()
    wide = make_columns(6, u=[0] * 6, width=[W] * 6, v_top=[0] * 6, v_bottom=[H - 1] * 6)
    narrow = make_columns(1, u=[3], width=[2], v_top=[4], v_bottom=[6])
    for cols in (wide, narrow):
        np.testing.assert_allclose(core.p_uon(cols, probs), reference(cols, probs, np.ones((H, W)), 0.1)[0], rtol=1e-5)


def test_uint8_heat_map_reads_like_the_float_one():
    probs = np.random.default_rng(2).dirichlet([1, 1, 1], size=(H, W)).astype(np.float32).transpose(2, 0, 1).copy()
    q = (probs * 255).round().astype(np.uint8)
    cols = make_columns(2, u=[0, 10], width=[8, 5], v_top=[2, 5], v_bottom=[10, 20])
    np.testing.assert_allclose(core.p_uon(cols, q), core.p_uon(cols, probs), atol=3e-3)
