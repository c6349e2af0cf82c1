"""What the engine drives and asks: the rig's instruments, camera, tracker and model, and their adapters."""
