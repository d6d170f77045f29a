"""Camera sources: the Lost and Found layout reader/writer (laf), the synthetic scene renderer (synth)."""
