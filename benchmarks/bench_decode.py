"""Decode throughput of the streaming decoders (frames/s) on the daemon's typical traffic, fed in chunks.

Run: .venv/bin/python benchmarks/bench_decode.py
"""

from __future__ import annotations

import statistics
import time

from firmware_protocol.frames import (
    FunctionCode,
    ReadResponse,
    RequestDecoder,
    ResponseDecoder,
    WriteMultipleResponse,
    encode,
)
from firmware_protocol.registers import read_cb405_inputs_request, read_pic_inputs_request, wheel_command_request

REPEATS = 7


def _stream(frames: list[bytes], copies: int) -> bytes:
    return b"".join(frames) * copies


def _run(decoder_cls: type[RequestDecoder] | type[ResponseDecoder], stream: bytes, chunk: int, expected: int) -> list[float]:
    rates = []
    for _ in range(REPEATS):
        decoder = decoder_cls(max_pending=1 << 30)
        t0 = time.perf_counter()
        n = 0
        for i in range(0, len(stream), chunk):
            decoder.receive_data(stream[i : i + chunk])
            while decoder.next_frame() is not None:
                n += 1
        elapsed = time.perf_counter() - t0
        assert n == expected, (n, expected)
        rates.append(n / elapsed)
    return rates


def main() -> None:
    copies = 2000
    requests = [encode(read_cb405_inputs_request()), encode(wheel_command_request(-0.2, 0.25, 7)), encode(read_pic_inputs_request())]
    responses = [
        encode(ReadResponse(1, FunctionCode.READ_INPUT, tuple(range(14)))),
        encode(WriteMultipleResponse(1, 0x100, 3)),
        encode(ReadResponse(2, FunctionCode.READ_INPUT, tuple(range(32)))),
    ]
    print(f"decode throughput, {REPEATS} runs each, median (min..max) frames/s")
    for label, cls, frames in (("requests (slave side)", RequestDecoder, requests), ("responses (master side)", ResponseDecoder, responses)):
        stream = _stream(frames, copies)
        mean_len = len(stream) / (copies * len(frames))
        for chunk in (1, 8, 64, 4096):
            rates = _run(cls, stream, chunk, copies * len(frames))
            print(f"  {label:24s} chunk {chunk:5d} B  mean frame {mean_len:5.1f} B: "
                  f"{statistics.median(rates):9.0f}  ({min(rates):.0f}..{max(rates):.0f})")
    # For scale: a 19200-baud 8E1 line carries at most 19200 / 11 / mean bytes per frame.
    print(f"  line capacity at 19200 8E1 for the response mix: {19200 / 11 / (len(b''.join(responses)) / 3):.0f} frames/s")


if __name__ == "__main__":
    main()
