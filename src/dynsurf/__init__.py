"""dynsurf: adaptive neural dynamic surface control."""
