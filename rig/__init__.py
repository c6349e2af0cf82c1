"""Rig control: instruments, safety, campaigns, recording, comparison, REST API, CLI."""
