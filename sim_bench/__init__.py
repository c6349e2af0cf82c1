"""Physics of the vibro-impact capsule and the bench's digital twin."""
