"""Synthetic stereo scenes in the Lost and Found layout: scene specs, world geometry, renderer."""
