import os

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import all as all_dialect  # noqa: E402
from pymavlink.generator import mavparse  # noqa: E402

from onboard.link.dialect_loader import DIALECT_XML, generate, load_dialect  # noqa: E402


def own_messages():
    xml = mavparse.MAVXML(str(DIALECT_XML), "2.0")
    return xml


def test_project_message_ids_collide_with_nothing_in_pymavlink_all_dialect():
    xml = own_messages()
    ids = [m.id for m in xml.message if m.name not in ("PROTOCOL_VERSION", "COMMAND_CANCEL")]
    assert ids and all(53200 <= i < 53300 for i in ids)
    assert not set(ids) & set(all_dialect.mavlink_map)
    names = {m.name for m in xml.message}
    assert not names & {cls.msgname for cls in all_dialect.mavlink_map.values()}


def test_generated_module_matches_the_xml():
    d = load_dialect()
    xml = own_messages()
    for m in xml.message:
        cls = d.mavlink_map[m.id]
        assert cls.msgname == m.name
        assert cls.fieldnames == [f.name for f in m.fields]
        assert cls.crc_extra == m.crc_extra
    for enum in xml.enum:
        for entry in enum.entry:
            if not entry.autovalue and not entry.name.endswith("_ENUM_END"):
                assert getattr(d, entry.name) == entry.value
    assert d.MAVLINK_MSG_ID_MANUAL_CONTROL == 69          # common.xml is included
    assert d.MAVLink_protocol_version_message.crc_extra == 217   # standard PROTOCOL_VERSION, redeclared
    assert (d.MAVLINK_MSG_ID_COMMAND_CANCEL, d.MAVLink_command_cancel_message.crc_extra) == (80, 14)   # standard


def test_regenerating_from_the_xml_gives_the_cached_module_byte_for_byte(tmp_path):
    d = load_dialect()
    out = tmp_path / "regen.py"
    generate(DIALECT_XML, out)
    assert out.read_bytes() == open(d.__file__, "rb").read()


def test_dialect_messages_round_trip():
    d = load_dialect()
    mav = d.MAVLink(None, 1, 1)
    msg = d.MAVLink_dualarm_safety_status_message(7, 2 | 32, [0.1, 0.2], 0.05, 0.01, [3, 0], [1, 0], 1, 0, 1,
                                                  b"long_arm_link4|base_link")
    back = d.MAVLink(None, 0, 0).decode(bytearray(msg.pack(mav)))
    assert back.active_codes == 34 and back.wall_contacts == [3, 0]
    assert back.min_pair == "long_arm_link4|base_link"
