"""Real-stimulator path: ScienceMode2 codec, RehaStim2 driver, device emulator,
real-time loop, safety supervisor and trial log (safety.md R1-R13; docs/hardware.md)."""
