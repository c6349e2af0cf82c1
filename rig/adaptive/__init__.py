"""Adaptive plans: the box they search and the procedures that choose the next trial."""
