"""Model parameters identified from recorded campaigns."""
