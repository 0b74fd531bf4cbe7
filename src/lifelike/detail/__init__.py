"""detail stage."""
