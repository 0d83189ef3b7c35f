"""STATUSTEXT in full: MAVLink 2's chunking of texts longer than one message.

STATUSTEXT carries 50 bytes of text. MAVLink 2 adds ``id`` and ``chunk_seq`` (common.xml): a
longer text goes out as consecutive STATUSTEXTs with the same non-zero ``id`` and ``chunk_seq``
0, 1, …; every chunk but the last is full (50 bytes, no terminator), so a receiver knows the
text is complete at the first chunk shorter than 50 bytes (an empty one if the text fills its
last chunk exactly). A text that fits in one message goes out with ``id`` 0, as MAVLink 1 sent
it. MAVProxy, QGroundControl and MAVSDK reassemble these.

Texts are cut on UTF-8 character boundaries, so each chunk decodes on its own.
"""

from __future__ import annotations

from collections.abc import Iterator

CHUNK = 50  # bytes of text in one STATUSTEXT
MAX_CHUNKS = 8  # longer texts are cut (with "…") rather than flood a radio link


def chunks(text: str) -> list[bytes]:
    """The text as STATUSTEXT payloads: one if it fits, else full chunks and a short last."""
    data = text.encode()
    if len(data) <= CHUNK:
        return [data]
    out: list[bytes] = []
    while data and len(out) < MAX_CHUNKS:
        cut = min(CHUNK, len(data))
        while cut < len(data) and cut > 0 and (data[cut] & 0xC0) == 0x80:
            cut -= 1  # never split a multi-byte character
        out.append(data[:cut])
        data = data[cut:]
    if data:  # too long: end the last chunk with an ellipsis
        last = out[-1]
        ellipsis = "…".encode()
        cut = CHUNK - len(ellipsis)
        while cut > 0 and (last[cut] & 0xC0) == 0x80:
            cut -= 1
        out[-1] = last[:cut] + ellipsis
    if len(out[-1]) == CHUNK:
        out.append(b"")  # the terminator: a receiver waits for a chunk shorter than 50
    return out


class StatusTextSender:
    """Encodes texts as (possibly chunked) STATUSTEXT messages, numbering chunked texts."""

    def __init__(self, mav):
        self.mav = mav
        self._next_id = 0

    def messages(self, severity: int, text: str) -> Iterator:
        parts = chunks(text)
        if len(parts) == 1:
            yield self.mav.statustext_encode(severity, parts[0], 0, 0)
            return
        self._next_id = self._next_id % 0xFFFF + 1  # 1..65535: 0 means "not chunked"
        for seq, part in enumerate(parts):
            yield self.mav.statustext_encode(severity, part, self._next_id, seq)


def reassemble(messages) -> list[str]:
    """Whole texts from STATUSTEXT messages of one sender, in arrival order (for clients and
    tests): chunks with the same id are joined until the first short chunk."""
    texts: list[str] = []
    pending: dict[int, list[str]] = {}
    for m in messages:
        ident = getattr(m, "id", 0) if hasattr(m, "chunk_seq") else 0
        text = m.text if isinstance(m.text, str) else m.text.decode(errors="replace")
        if ident == 0:
            texts.append(text)
            continue
        parts = pending.setdefault(ident, [])
        parts.append(text)
        if len(text.encode()) < CHUNK:
            texts.append("".join(parts))
            del pending[ident]
    return texts
