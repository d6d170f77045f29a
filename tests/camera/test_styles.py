"""The held-out style family shares no generator with the training style, and training refuses it."""

from __future__ import annotations

import numpy as np
import pytest

from services.camera.synth import render as render_mod
from services.camera.synth import scene as scene_mod
from services.camera.synth import styles
from services.camera.synth.scene import PALETTES, random_camera, random_scene
from services.camera.synth_command import frame_ref


def _colours(palette_names):
    return [np.asarray(c) for name in palette_names for group in PALETTES[name].values() for c in group]


@pytest.mark.parametrize("held_out", styles.HELD_OUT_STYLES)
def test_held_out_style_shares_no_generator_with_training(held_out):
    test_gens = styles.STYLES[held_out].generators()
    for train in styles.TRAIN_STYLES:
        train_gens = styles.STYLES[train].generators()
        assert set(test_gens) == set(train_gens)  # the same slots ...
        shared = {slot for slot in test_gens if test_gens[slot] is train_gens[slot]}
        assert not shared, f"style {held_out} reuses {shared} of style {train}"
        # ... and no function object appears in both, whatever slot it fills
        assert not {id(f) for f in test_gens.values()} & {id(f) for f in train_gens.values()}
        assert not set(styles.STYLES[held_out].palettes) & set(styles.STYLES[train].palettes)


def test_held_out_palette_colours_are_far_from_every_training_colour():
    train = _colours(p for s in styles.TRAIN_STYLES for p in styles.STYLES[s].palettes)
    for s in styles.HELD_OUT_STYLES:
        for c in _colours(styles.STYLES[s].palettes):
            assert min(np.abs(c - t).max() for t in train) > 0.03, c


@pytest.mark.parametrize("style", sorted(styles.STYLES))
def test_rendering_a_style_calls_only_its_own_generators(monkeypatch, style):
    called = []

    def spy(style, slot, fn):
        def wrapped(*a, **k):
            called.append((style, slot))
            return fn(*a, **k)
        return wrapped

    for name, st in list(styles.STYLES.items()):
        wrapped = {slot: spy(name, slot, fn) for slot, fn in st.generators().items()}
        monkeypatch.setitem(styles.STYLES, name, styles.Style(name=name, palettes=st.palettes, **wrapped))
    rng = np.random.default_rng(3)
    spec = random_scene(rng, "test", style)
    render_mod.render(spec, random_camera(np.random.default_rng(1), 128), noise_sigma=0)
    assert called and {s for s, _ in called} == {style}
    assert {"road", "sky", "lighting", "draw_light"} <= {slot for _, slot in called}


def test_held_out_style_never_makes_training_data():
    with pytest.raises(ValueError, match="held out"):
        random_scene(np.random.default_rng(0), "train", "B")
    ref = frame_ref(1, 0, 20, "B")
    with pytest.raises(ValueError, match="held-out style"):
        styles.check_trainable(ref.scene)
    styles.check_trainable(frame_ref(1, 0, 20, "A").scene)  # the training style passes
    with pytest.raises(ValueError, match="unknown render style"):
        random_scene(np.random.default_rng(0), "test", "Z")


def test_the_second_training_style_is_a_look_of_its_own():
    # style C exists so that training sees more than one look: it shares no generator with style A
    a, c = styles.STYLES["A"].generators(), styles.STYLES["C"].generators()
    assert not {id(f) for f in a.values()} & {id(f) for f in c.values()}
    assert "C" in styles.TRAIN_STYLES
    spec = random_scene(np.random.default_rng(5), "train", "C")
    styles.check_trainable(frame_ref(1, 0, 20, "C").scene)
    img = render_mod.render(spec, random_camera(np.random.default_rng(1), 256), noise_sigma=0)
    assert img.left.std() > 5 and (img.labels == 1).mean() > 0.1  # a textured picture with a road in it


def test_style_a_scenes_are_unchanged_by_the_style_registry():
    # style A draws the same random numbers as before styles existed: its light is the old draw
    rng = np.random.default_rng(11)
    spec = random_scene(rng, "train")
    assert spec.style == "A" and spec.light.sun_rgb == (1.0, 1.0, 1.0) and spec.light.haze_m > 1e8
    assert spec.road.asphalt != random_scene(np.random.default_rng(11), "test", "B").road.asphalt
    assert scene_mod.LightSpec().ambient_rgb == (1.0, 1.0, 1.0)
