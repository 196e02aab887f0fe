"""In-process hardware emulator: the chair, its room, and both boards' firmware, byte for byte."""
