"""Hypothesis strategies that mutate valid input: flip bits, overwrite, insert and delete bytes or characters."""

from __future__ import annotations

from hypothesis import strategies as st

# One edit: (kind, position as a fraction of the length, payload).
_edits = st.tuples(
    st.sampled_from(["flip", "set", "insert", "delete", "duplicate"]),
    st.floats(0.0, 1.0, allow_nan=False),
    st.integers(0, 255),
    st.integers(1, 16),
)


def apply_edits(data: bytes, edits: list[tuple[str, float, int, int]]) -> bytes:
    """`data` after each edit in turn (an edit past the end acts at the end)."""
    out = bytearray(data)
    for kind, where, byte, run in edits:
        i = min(int(where * len(out)), max(len(out) - 1, 0))
        if kind == "flip" and out:
            out[i] ^= 1 << (byte % 8)
        elif kind == "set" and out:
            out[i] = byte
        elif kind == "insert":
            out[i:i] = bytes([byte]) * run
        elif kind == "delete":
            del out[i : i + run]
        elif kind == "duplicate":
            out[i:i] = out[i : i + run]
    return bytes(out)


def mutated_bytes(seed: bytes, max_edits: int = 8) -> st.SearchStrategy[bytes]:
    """`seed` with 1..max_edits random byte-level edits."""
    return st.lists(_edits, min_size=1, max_size=max_edits).map(lambda edits: apply_edits(seed, edits))


# Characters that matter to TOML and JSON syntax, plus digits, letters and a few non-ASCII ones.
_SYNTAX = list('[]{}=,."\'#\n\t -+_:0123456789eEtrufalsninf') + ["é", "\u2028", "\x00", "\x7f"]


def apply_text_edits(text: str, edits: list[tuple[str, float, int, int]]) -> str:
    """`text` after each edit in turn, with characters that matter to TOML and JSON (stays valid text)."""
    chars = list(text)
    for kind, where, code, run in edits:
        i = min(int(where * len(chars)), max(len(chars) - 1, 0))
        c = _SYNTAX[code % len(_SYNTAX)]
        if kind in ("flip", "set") and chars:
            chars[i] = c
        elif kind == "insert":
            chars[i:i] = [c] * run
        elif kind == "delete":
            del chars[i : i + run]
        elif kind == "duplicate":
            chars[i:i] = chars[i : i + run]
    return "".join(chars)


def mutated_text(seed: str, max_edits: int = 8) -> st.SearchStrategy[str]:
    """`seed` with 1..max_edits character-level edits that keep it valid UTF-8 text."""
    return st.lists(_edits, min_size=1, max_size=max_edits).map(lambda edits: apply_text_edits(seed, edits))
