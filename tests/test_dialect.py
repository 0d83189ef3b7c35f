"""The project's MAVLink dialect module matches ``bridge/dialect/crp.xml``.

``bridge.dialect.load()`` imports the module that the package build generated with pymavlink's
mavgen (``setup.py``), or, when the XML changed since, generates one and caches it under a key
derived from the XML and the pymavlink version. A stale or mis-built module would not fail
loudly: a wrong CRC_EXTRA makes every CRP_STATUS look corrupt to the other side (dropped in
silence by robust parsers, and the lockstep SITL then waits for a status that never arrives), a
wrong field order garbles values. So the module is checked against the XML read independently
(xml.etree, with the wire order and CRC_EXTRA computed here from the MAVLink rules and compared
with pymavlink's mavparse), against a fresh mavgen run, and by packing and parsing frames.
"""

from __future__ import annotations

import hashlib
import importlib.util
import math
import random
import shutil
import sys
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType

import pytest

import bridge.dialect as dialect

XML = dialect.XML
# Sizes of the MAVLink base types, and their struct codes (little-endian wire format).
TYPES = {
    "char": (1, "c"),
    "int8_t": (1, "b"),
    "uint8_t": (1, "B"),
    "uint8_t_mavlink_version": (1, "B"),
    "int16_t": (2, "h"),
    "uint16_t": (2, "H"),
    "int32_t": (4, "i"),
    "uint32_t": (4, "I"),
    "int64_t": (8, "q"),
    "uint64_t": (8, "Q"),
    "float": (4, "f"),
    "double": (8, "d"),
}
# The message id range crp.xml reserves for itself (see the comment at its top).
CRP_ID_RANGE = range(52500, 52600)


@dataclass(frozen=True)
class XmlField:
    name: str
    type: str  # the base type, e.g. "float" for "float[3]"
    array_length: int  # 0 for a scalar
    enum: str | None
    extension: bool  # after <extensions/>: not sorted, not in CRC_EXTRA

    @property
    def size(self) -> int:
        return TYPES[self.type][0]


@dataclass(frozen=True)
class XmlMessage:
    id: int
    name: str
    fields: tuple[XmlField, ...]

    @property
    def wire_fields(self) -> list[XmlField]:
        """Wire order: base fields stably sorted by element size, largest first, then the
        extension fields as declared."""
        base = [f for f in self.fields if not f.extension]
        return sorted(base, key=lambda f: -f.size) + [f for f in self.fields if f.extension]

    @property
    def struct_format(self) -> str:
        codes = []
        for f in self.wire_fields:
            code = TYPES[f.type][1]
            if f.array_length:
                code = f"{f.array_length}{'s' if f.type == 'char' else code}"
            codes.append(code)
        return "<" + "".join(codes)


def parse_messages(path: Path) -> list[XmlMessage]:
    """The messages a dialect XML defines itself (not those of its includes)."""
    messages = []
    for m in ET.parse(path).getroot().iterfind("messages/message"):
        fields, extension = [], False
        for child in m:
            if child.tag == "extensions":
                extension = True
            elif child.tag == "field":
                base, _, rest = child.attrib["type"].partition("[")
                length = int(rest.rstrip("]")) if rest else 0
                enum = child.attrib.get("enum")
                fields.append(XmlField(child.attrib["name"], base, length, enum, extension))
        messages.append(XmlMessage(int(m.attrib["id"]), m.attrib["name"], tuple(fields)))
    return messages


def parse_enums(path: Path) -> dict[str, dict[int, str]]:
    """enum name -> {value: entry name}; an entry without a value follows the previous one."""
    enums = {}
    for e in ET.parse(path).getroot().iterfind("enums/enum"):
        entries, last = {}, -1
        for entry in e.iterfind("entry"):
            value = int(entry.attrib["value"], 0) if "value" in entry.attrib else last + 1
            entries[value] = entry.attrib["name"]
            last = value
        enums[e.attrib["name"]] = entries
    return enums


def x25(data: bytes, crc: int = 0xFFFF) -> int:
    """CRC-16/MCRF4XX, MAVLink's checksum, written out here rather than taken from pymavlink."""
    for byte in data:
        tmp = (byte ^ crc) & 0xFF
        tmp = (tmp ^ (tmp << 4)) & 0xFF
        crc = ((crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF
    return crc


def crc_extra(message: XmlMessage) -> int:
    """MAVLink's CRC_EXTRA: the CRC of the name and the base fields in wire order, folded."""
    data = (message.name + " ").encode()
    for f in message.wire_fields:
        if f.extension:
            continue
        kind = "uint8_t" if f.type == "uint8_t_mavlink_version" else f.type
        data += f"{kind} {f.name} ".encode()
        if f.array_length:
            data += bytes([f.array_length])
    crc = x25(data)
    return (crc & 0xFF) ^ (crc >> 8)


MESSAGES = parse_messages(XML)
ENUMS = parse_enums(XML)


def includes_of(xml: Path, search: Path) -> set[str]:
    """File names ``xml`` includes, transitively, looked up in ``search``."""
    found: set[str] = set()
    todo = [xml]
    while todo:
        for inc in ET.parse(todo.pop()).getroot().iterfind("include"):
            name = inc.text.strip()
            if name not in found:
                found.add(name)
                todo.append(search / name)
    return found


def import_file(path: Path, name: str) -> ModuleType:
    """Import a generated module under a private name (never as ``crp_dialect``, the name
    load() registers, so that the two cannot be confused)."""
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def loaded() -> ModuleType:
    """The module the project uses."""
    return dialect.load()


@pytest.fixture(scope="module")
def regenerated(tmp_path_factory: pytest.TempPathFactory) -> ModuleType:
    """crp.xml run through mavgen here, independently of bridge.dialect.build()."""
    import pymavlink
    from pymavlink.generator import mavgen

    work = tmp_path_factory.mktemp("regenerated")
    v20 = Path(pymavlink.__file__).parent / "dialects" / "v20"
    for name in includes_of(XML, v20):
        shutil.copy(v20 / name, work)
    shutil.copy(XML, work)
    out = work / "crp.py"
    opts = mavgen.Opts(output=str(out), wire_protocol="2.0", language="Python3")
    assert mavgen.mavgen(opts, [str(work / XML.name)])
    return import_file(out, "crp_dialect_regenerated")


def test_xml_defines_messages_in_the_reserved_id_range():
    """Guards the parametrized tests against checking nothing, and keeps crp's ids clear of the
    other dialects' ranges, as crp.xml's header promises."""
    assert "CRP_STATUS" in {m.name for m in MESSAGES}
    assert "CRP_PHASE" in ENUMS
    for m in MESSAGES:
        assert m.id in CRP_ID_RANGE, f"{m.name} has id {m.id}, outside {CRP_ID_RANGE}"


def test_xml_reading_agrees_with_pymavlink_on_its_own_dialects():
    """The helpers above (wire order, struct layout, CRC_EXTRA) reproduce pymavlink's prebuilt
    common dialect for every message of common.xml and its includes: extension fields, char
    and numeric arrays and uint8_t_mavlink_version are all exercised there, even where
    crp.xml does not use them yet."""
    import pymavlink
    from pymavlink.dialects.v20 import common

    v20 = Path(pymavlink.__file__).parent / "dialects" / "v20"
    checked = 0
    for name in ["common.xml", *sorted(includes_of(v20 / "common.xml", v20))]:
        for m in parse_messages(v20 / name):
            cls = common.mavlink_map[m.id]
            assert cls.ordered_fieldnames == [f.name for f in m.wire_fields], m.name
            assert cls.array_lengths == [f.array_length for f in m.wire_fields], m.name
            assert cls.unpacker.format == m.struct_format, m.name
            assert cls.crc_extra == crc_extra(m), m.name
            checked += 1
    assert checked == len(common.mavlink_map)


@pytest.mark.parametrize("message", MESSAGES, ids=[m.name for m in MESSAGES])
def test_crc_extra_agrees_with_mavparse(message: XmlMessage):
    """Our reading of the XML (fields, wire order, CRC_EXTRA) is pymavlink's reading."""
    from pymavlink.generator import mavparse

    parsed = {m.name: m for m in mavparse.MAVXML(str(XML), mavparse.PROTOCOL_2_0).message}
    theirs = parsed[message.name]
    assert theirs.id == message.id
    assert theirs.fieldnames == [f.name for f in message.fields]
    assert theirs.ordered_fieldnames == [f.name for f in message.wire_fields]
    assert theirs.crc_extra == crc_extra(message)


@pytest.mark.parametrize("which", ["loaded", "regenerated"])
@pytest.mark.parametrize("message", MESSAGES, ids=[m.name for m in MESSAGES])
def test_message_matches_xml(message: XmlMessage, which: str, request: pytest.FixtureRequest):
    module = request.getfixturevalue(which)
    assert getattr(module, f"MAVLINK_MSG_ID_{message.name}") == message.id
    cls = module.mavlink_map[message.id]
    assert cls.msgname == message.name
    assert cls.fieldnames == [f.name for f in message.fields]
    assert cls.ordered_fieldnames == [f.name for f in message.wire_fields]
    # fieldtypes follow the declaration; array_lengths follow the wire order.
    assert cls.fieldtypes == [
        "uint8_t" if f.type == "uint8_t_mavlink_version" else f.type for f in message.fields
    ]
    assert cls.array_lengths == [f.array_length for f in message.wire_fields]
    assert cls.fieldenums_by_name == {f.name: f.enum for f in message.fields if f.enum}
    assert cls.unpacker.format == message.struct_format
    assert cls.crc_extra == crc_extra(message)


@pytest.mark.parametrize("which", ["loaded", "regenerated"])
@pytest.mark.parametrize("enum", sorted(ENUMS))
def test_enum_matches_xml(enum: str, which: str, request: pytest.FixtureRequest):
    module = request.getfixturevalue(which)
    expected = ENUMS[enum]
    # mavgen adds <ENUM>_ENUM_END = highest value + 1; it is not an entry of the XML.
    entries = {v: e.name for v, e in module.enums[enum].items() if e.name != f"{enum}_ENUM_END"}
    assert entries == expected
    for value, name in expected.items():
        assert getattr(module, name) == value


def test_loaded_module_is_a_fresh_mavgen_output(loaded: ModuleType, regenerated: ModuleType):
    """Line by line, the module in use is what mavgen makes of crp.xml now, so it is not stale.

    Only DIALECT may differ (mavgen names it after the output file: "crp_v20" for the build's,
    "crp.<pid>" for a cached one, written to a temporary file first; nothing in pymavlink reads
    it), and the first line, which records the XML's hash."""

    def lines(module: ModuleType) -> list[str]:
        text = Path(module.__file__).read_text(encoding="utf-8")
        return [
            line
            for line in text.splitlines()
            if not line.startswith(("DIALECT = ", dialect.KEY_LINE))
        ]

    assert lines(loaded) == lines(regenerated)
    assert loaded.WIRE_PROTOCOL_VERSION == "2.0"


def test_common_messages_match_pymavlink_common(loaded: ModuleType):
    """crp.xml includes common.xml: every common message parses as pymavlink's own common
    dialect (what PX4 and QGroundControl speak) would parse it."""
    from pymavlink.dialects.v20 import common

    assert len(common.mavlink_map) > 200
    for msgid, cls in common.mavlink_map.items():
        ours = loaded.mavlink_map.get(msgid)
        assert ours is not None, f"{cls.msgname} ({msgid}) is missing from the crp dialect"
        assert (ours.msgname, ours.crc_extra) == (cls.msgname, cls.crc_extra)


def _sample_values(module: ModuleType, cls: type, seed: str) -> dict[str, object]:
    """Field values that survive the wire exactly: integers in range (valid entries for enum
    fields), floats on a 1/8 grid (exact in float32), short strings in char arrays."""
    rng = random.Random(seed)
    values: dict[str, object] = {}
    for i, (name, kind) in enumerate(zip(cls.fieldnames, cls.fieldtypes, strict=True)):
        length = cls.array_lengths[cls.orders[i]]
        enum = cls.fieldenums_by_name.get(name)
        if kind == "char":
            values[name] = b"crp"[: max(length, 1)]
            continue

        def one(kind: str = kind, enum: str | None = enum) -> object:
            if kind in ("float", "double"):
                return rng.randint(-8000, 8000) / 8
            if enum is not None and not module.enums[enum].bitmask:
                valid = [v for v, e in module.enums[enum].items() if not e.name.endswith("_END")]
                return rng.choice(valid)
            bits = 8 * TYPES[kind][0]
            if kind.startswith("u"):
                return rng.randrange(1, 2**bits)
            return rng.randrange(-(2 ** (bits - 1)), 2 ** (bits - 1))

        values[name] = [one() for _ in range(length)] if length else one()
    return values


def _roundtrip(module: ModuleType, msg) -> object:
    """Pack ``msg`` as system 1, component 191 (the companion) and parse it back."""
    sender = module.MAVLink(None, srcSystem=1, srcComponent=191)
    frame = msg.pack(sender)
    assert frame[0] == module.PROTOCOL_MARKER_V2  # MAVLink 2: ids above 255 need it
    # type(msg).id: several messages have a field called "id", which shadows the class's.
    assert int.from_bytes(frame[7:10], "little") == type(msg).id
    receiver = module.MAVLink(None, srcSystem=255, srcComponent=0)
    parsed = receiver.parse_buffer(frame)
    assert parsed is not None and len(parsed) == 1
    (got,) = parsed
    assert got.get_type() == msg.get_type()
    assert (got.get_srcSystem(), got.get_srcComponent()) == (1, 191)
    return got


# The crp messages, and the common ones the pipeline reads from and writes to PX4 through the
# crp dialect (several with extension fields, one with a char array).
ROUNDTRIP = [m.name for m in MESSAGES] + [
    "HIGHRES_IMU",
    "ATTITUDE",
    "ATTITUDE_QUATERNION",
    "SET_ATTITUDE_TARGET",
    "NAMED_VALUE_FLOAT",
    "STATUSTEXT",
]


@pytest.mark.parametrize("name", ROUNDTRIP)
def test_pack_parse_roundtrip(loaded: ModuleType, name: str):
    cls = loaded.mavlink_map[getattr(loaded, f"MAVLINK_MSG_ID_{name}")]
    values = _sample_values(loaded, cls, name)
    got = _roundtrip(loaded, cls(**values))
    for field, value in values.items():
        expected = value.decode() if isinstance(value, bytes) else value
        assert getattr(got, field) == expected, field


def test_crp_status_roundtrip_with_nan(loaded: ModuleType):
    """As the pipeline sends it before a collision: NaN CRI and wall normal (the echo
    companion sends exactly this), and then a characterized collision."""
    mav = loaded.MAVLink(None, srcSystem=1, srcComponent=191)
    nan = math.nan
    got = _roundtrip(loaded, mav.crp_status_encode(123_456_789, nan, [nan, nan, nan], 0, 0))
    assert got.time_usec == 123_456_789
    assert math.isnan(got.cri) and all(math.isnan(x) for x in got.wall_normal)
    assert (got.collision, got.phase) == (0, loaded.CRP_PHASE_IDLE)

    t = 2**40 + 7  # beyond 32 bits: time_usec really is 64-bit on the wire
    sent = mav.crp_status_encode(t, -0.375, [-1.0, 0.0, 0.0], 1, loaded.CRP_PHASE_CHARACTERIZED)
    got = _roundtrip(loaded, sent)
    assert (got.time_usec, got.cri, list(got.wall_normal)) == (t, -0.375, [-1.0, 0.0, 0.0])
    assert loaded.enums["CRP_PHASE"][got.phase].name == "CRP_PHASE_CHARACTERIZED"


def test_receiver_rejects_a_frame_with_another_crc_extra(loaded: ModuleType):
    """Why CRC_EXTRA must match the XML on both sides: a frame checksummed with any other value
    is rejected as corrupt."""
    sender = loaded.MAVLink(None, srcSystem=1, srcComponent=191)
    msg = sender.crp_status_encode(1, 0.5, [1.0, 0.0, 0.0], 1, 2)
    payload = msg.unpacker.pack(1, 0.5, 1.0, 0.0, 0.0, 1, 2)
    good = msg._pack(sender, msg.crc_extra, payload)
    bad = msg._pack(sender, (msg.crc_extra + 1) & 0xFF, payload)
    assert loaded.MAVLink(None).parse_buffer(good) is not None
    with pytest.raises(loaded.MAVError, match="CRC"):
        loaded.MAVLink(None).parse_buffer(bad)


def test_cache_key_follows_the_xml_content(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    """The cache directory is keyed by the XML's bytes and the pymavlink version (not by the
    path): an edited XML or another pymavlink never reuses a module built from something else.
    Works on copies; the real crp.xml is not touched."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    real = dialect._cache_dir()
    assert real.parent == tmp_path / "cache" / "crp" / "dialect"

    same = tmp_path / "same" / "crp.xml"
    same.parent.mkdir()
    shutil.copy(XML, same)
    edited = tmp_path / "edited" / "crp.xml"
    edited.parent.mkdir()
    text = XML.read_text(encoding="utf-8")
    marker = '<entry value="6" name="CRP_PHASE_ABORTED">'
    assert marker in text
    extra = '<entry value="99" name="CRP_PHASE_TESTING"><description>t</description></entry>'
    edited.write_text(text.replace(marker, extra + marker), encoding="utf-8")

    monkeypatch.setattr(dialect, "XML", same)
    assert dialect._cache_dir() == real  # same bytes elsewhere: same key
    monkeypatch.setattr(dialect, "XML", edited)
    assert dialect._cache_dir() != real
    monkeypatch.setattr(dialect, "XML", XML)
    monkeypatch.setattr(dialect, "version", lambda name: "0.0.0")
    assert dialect._cache_dir() != real


def test_load_builds_a_new_module_for_an_edited_xml(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, loaded: ModuleType
):
    """End to end: with an edited copy of the XML, load() builds into a new cache directory and
    the module has the edit, while the project's module is left alone."""
    edited = tmp_path / "crp.xml"
    text = XML.read_text(encoding="utf-8")
    marker = '<entry value="6" name="CRP_PHASE_ABORTED">'
    extra = '<entry value="99" name="CRP_PHASE_TESTING"><description>t</description></entry>'
    edited.write_text(text.replace(marker, extra + marker), encoding="utf-8")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    monkeypatch.setattr(dialect, "XML", edited)
    # load() registers its module as sys.modules["crp_dialect"]: put the project's back after.
    monkeypatch.setitem(sys.modules, "crp_dialect", sys.modules.get("crp_dialect", loaded))

    module = dialect.load.__wrapped__()  # past functools.cache, which holds the real one
    assert Path(module.__file__).parent == dialect._cache_dir()
    assert dialect.built_is_current(Path(module.__file__))  # it records the edited XML's hash
    assert module.CRP_PHASE_TESTING == 99
    assert not hasattr(loaded, "CRP_PHASE_TESTING")
    assert Path(loaded.__file__).parent.name != dialect._cache_dir().name


def test_loaded_module_is_the_build_time_one(loaded: ModuleType):
    """The install generated the module (setup.py), from crp.xml as it is now, so nothing is
    written at run time; its first line records the XML's hash."""
    assert Path(loaded.__file__) == dialect.BUILT
    assert dialect.built_is_current()
    first = dialect.BUILT.read_text(encoding="utf-8").splitlines()[0]
    assert first == dialect.KEY_LINE + hashlib.sha256(XML.read_bytes()).hexdigest()


def test_an_edited_xml_makes_the_build_time_module_stale(tmp_path: Path, monkeypatch):
    edited = tmp_path / "crp.xml"
    edited.write_text(XML.read_text(encoding="utf-8") + "<!-- edited -->\n", encoding="utf-8")
    monkeypatch.setattr(dialect, "XML", edited)
    assert not dialect.built_is_current()
    assert not dialect.built_is_current(tmp_path / "missing.py")
