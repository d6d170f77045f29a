"""Record bus traffic to MCAP and replay it: ``lostcargo record``, ``lostcargo replay``, the reader API."""
