"""head stage: the template head wrapped onto the reconstruction."""
