"""One router per resource; ``services.gateway.main`` includes them all."""
