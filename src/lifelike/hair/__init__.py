"""hair stage."""
