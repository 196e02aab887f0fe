"""Tests of the pure wire protocol: CRC, frames, streaming decoders, register maps."""
