"""Navigation layer: rotations, WGS-84 Earth model, strapdown mechanization (no gymnasium)."""
