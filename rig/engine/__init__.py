"""The campaign engine: plans, safety limits, the run loop and its record stream."""
