"""Video tracking of the capsule: scale, sub-pixel position, displacement and velocity in mm."""
