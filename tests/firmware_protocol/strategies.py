"""Hypothesis strategies of every valid frame of the protocol."""

from __future__ import annotations

from hypothesis import strategies as st

from firmware_protocol.frames import (
    ExceptionResponse,
    FunctionCode,
    ReadRequest,
    ReadResponse,
    UnknownRequest,
    WriteMultipleRequest,
    WriteMultipleResponse,
    WriteSingleRequest,
    WriteSingleResponse,
)

addresses = st.integers(1, 247)
u16 = st.integers(0, 0xFFFF)
reads = st.sampled_from([FunctionCode.READ_HOLDING, FunctionCode.READ_INPUT])
known = {0x03, 0x04, 0x06, 0x10}

read_requests = st.builds(ReadRequest, addresses, reads, u16, st.integers(1, 125))
write_single_requests = st.builds(WriteSingleRequest, addresses, u16, u16)
write_multiple_requests = st.builds(
    WriteMultipleRequest, addresses, u16, st.lists(u16, min_size=1, max_size=123).map(tuple)
)
unknown_requests = st.builds(
    UnknownRequest,
    addresses,
    st.integers(1, 0x7F).filter(lambda f: f not in known),
    st.binary(max_size=252),
)
requests = st.one_of(read_requests, write_single_requests, write_multiple_requests)

read_responses = st.builds(ReadResponse, addresses, reads, st.lists(u16, min_size=1, max_size=125).map(tuple))
write_single_responses = st.builds(WriteSingleResponse, addresses, u16, u16)
write_multiple_responses = st.builds(WriteMultipleResponse, addresses, u16, st.integers(1, 123))
exception_responses = st.builds(ExceptionResponse, addresses, st.integers(1, 0x7F), st.integers(0, 0xFF))
responses = st.one_of(read_responses, write_single_responses, write_multiple_responses, exception_responses)
