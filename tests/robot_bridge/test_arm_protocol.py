"""The sans-I/O arm link: bytes in, events out; commands in, bytes out."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from robot_bridge.protocol import (
    BadRequest,
    Connection,
    ConnectionClosed,
    ConnState,
    LineReader,
    LineTooLong,
    LocalProtocolError,
    Notice,
    NoticeReceived,
    RemoteProtocolError,
    Reply,
    ReplyReceived,
    Request,
    RequestPhase,
    RequestReceived,
    Role,
    parse_line,
)
from schemas.arm import MAX_LINE_BYTES, ErrorCode, Verb


def test_reader_joins_partial_lines_and_strips_crlf() -> None:
    r = LineReader()
    assert r.feed(b"1 PI") == []
    assert r.feed(b"NG\r\n2 STA") == [b"1 PING"]
    assert r.feed(b"TUS\n\n") == [b"2 STATUS", b""]


def test_reader_reports_overlong_line_once_and_resynchronises() -> None:
    r = LineReader(max_bytes=10)
    out = r.feed(b"x" * 8)
    out += r.feed(b"y" * 8)  # the limit is crossed without a newline: held memory stays bounded
    out += r.feed(b"zzz\n1 PING\n")
    assert out == [LineTooLong(19), b"1 PING"]


def test_line_of_exactly_the_limit_is_accepted() -> None:
    r = LineReader()
    line = b"a" * MAX_LINE_BYTES
    assert r.feed(line + b"\n") == [line]
    assert r.feed(line + b"b\n") == [LineTooLong(MAX_LINE_BYTES + 1)]


def test_line_of_the_limit_with_crlf_split_before_the_newline_is_accepted() -> None:
    r = LineReader()
    line = b"a" * MAX_LINE_BYTES
    assert r.feed(line + b"\r") == []
    assert r.feed(b"\n") == [line]
    assert r.feed(line + b"b\r") == []
    assert r.feed(b"\n") == [LineTooLong(MAX_LINE_BYTES + 2)]


def test_non_ascii_digits_are_refused_not_crashed_on() -> None:
    server = Connection(Role.SERVER)
    [bad, hello] = server.receive_data("\u00b2 PING\n1 HELLO proto=\u00b9\n".encode())
    assert isinstance(bad, BadRequest) and bad.reply.seq == 0 and bad.reply.code is ErrorCode.E_PARSE
    assert isinstance(hello, BadRequest) and hello.reply.seq == 1 and hello.reply.code is ErrorCode.E_PARSE
    client, _ = _pair()
    with pytest.raises(RemoteProtocolError):
        client.receive_data("\u00b2 ACK\n".encode())


def test_eof_mid_line_fails_cleanly() -> None:
    r = LineReader()
    r.feed(b"1 MOVEL x=1")
    with pytest.raises(RemoteProtocolError, match="middle of a line"):
        r.feed_eof()


@pytest.mark.parametrize(
    ("line", "cls"),
    [
        (b"7 MOVEL x=350.0 y=-20 z=80 rz=0 v=100", Request),
        (b"7 ACK", Reply),
        (b"7 DONE t=1.20", Reply),
        (b"7 ERR E_REACH target too far away", Reply),
        (b"* EVT ESTOP", Notice),
        (b"* HB t=12.5", Notice),
    ],
)
def test_parse_serialize_round_trip(line: bytes, cls: type) -> None:
    msg = parse_line(line)
    assert isinstance(msg, cls)
    assert msg.serialize() == line + b"\n"


def test_err_reply_carries_code_and_text() -> None:
    msg = parse_line(b"3 ERR E_LIMIT rz=400 outside the wrist range")
    assert isinstance(msg, Reply)
    assert (msg.seq, msg.code, msg.text) == (3, ErrorCode.E_LIMIT, "rz=400 outside the wrist range")


@pytest.mark.parametrize(
    ("line", "code", "seq"),
    [
        (b"\xff\xfe garbage", ErrorCode.E_PARSE, None),
        (b"hello there", ErrorCode.E_PARSE, None),
        (b"5 DANCE", ErrorCode.E_UNKNOWN, 5),
        (b"5 MOVEL x=1 y=2 z=3", ErrorCode.E_PARSE, 5),  # rz missing
        (b"5 MOVEL x=1 y=2 z=3 rz=nan", ErrorCode.E_PARSE, 5),
        (b"5 GRIP state=half", ErrorCode.E_PARSE, 5),
        (b"5 PING x", ErrorCode.E_PARSE, 5),
        (b"5 PING x=1", ErrorCode.E_PARSE, 5),
        (b"5 STATUS\x00", ErrorCode.E_PARSE, None),
    ],
)
def test_bad_lines_are_refused_with_a_code(line: bytes, code: ErrorCode, seq: int | None) -> None:
    with pytest.raises(RemoteProtocolError) as info:
        parse_line(line)
    assert info.value.code is code
    assert getattr(info.value, "seq", None) == seq


def test_request_validation_uses_the_schema() -> None:
    with pytest.raises(ValueError, match="seq"):
        Request(-1, Verb.PING)
    with pytest.raises(ValueError, match="needs"):
        Request(1, Verb.GRIP)
    long = {"x": "1" * 60, "y": "1" * 60, "z": "1" * 60, "rz": "1" * 60, "v": "1" * 60}
    with pytest.raises(LocalProtocolError, match="exceeds"):
        Request(1, Verb.MOVEL, long).serialize()


def _pair() -> tuple[Connection, Connection]:
    client, server = Connection(Role.CLIENT), Connection(Role.SERVER)
    seq, data = client.send_request(Verb.HELLO, {"proto": "1"})
    [ev] = server.receive_data(data)
    assert isinstance(ev, RequestReceived)
    client.receive_data(server.send_reply(Reply(seq, "ACK")) + server.send_reply(Reply(seq, "DONE")))
    return client, server


def test_handshake_opens_both_ends_and_sequence_ids_grow() -> None:
    client, server = _pair()
    assert client.state is ConnState.OPEN and server.state is ConnState.OPEN
    seqs = [client.send_request(Verb.PING)[0] for _ in range(3)]
    assert seqs == [2, 3, 4]
    assert set(client.pending) == {2, 3, 4}


def test_client_may_not_move_before_hello() -> None:
    client = Connection(Role.CLIENT)
    with pytest.raises(LocalProtocolError, match="before HELLO"):
        client.send_request(Verb.MOVEL, {"x": "1", "y": "1", "z": "1", "rz": "0"})


def test_server_refuses_motion_before_hello_but_keeps_going() -> None:
    server = Connection(Role.SERVER)
    events = server.receive_data(b"1 HOME\n2 PING\n")
    assert isinstance(events[0], BadRequest)
    assert events[0].reply.serialize().startswith(b"1 ERR E_PARSE HOME before HELLO")
    assert isinstance(events[1], RequestReceived)


def test_server_turns_garbage_into_err_replies_and_survives() -> None:
    _, server = _pair()
    events = server.receive_data(b"\x00\x01\x02\n" + b"z" * 300 + b"\n9 FLY\n10 PING\n")
    wires = [e.reply.serialize() for e in events if isinstance(e, BadRequest)]
    assert wires[0].startswith(b"0 ERR E_PARSE")
    assert wires[1].startswith(b"0 ERR E_PARSE line of 300 bytes")
    assert wires[2].startswith(b"9 ERR E_UNKNOWN")
    assert isinstance(events[3], RequestReceived) and events[3].request.seq == 10


def test_server_refuses_a_sequence_id_still_in_use() -> None:
    _, server = _pair()
    server.receive_data(b"5 PING\n")
    [ev] = server.receive_data(b"5 PING\n")
    assert isinstance(ev, BadRequest) and "still in use" in ev.reason


def test_done_before_ack_is_the_arms_fault() -> None:
    client, _server = _pair()
    seq, _ = client.send_request(Verb.PING)
    with pytest.raises(RemoteProtocolError, match="phase sent"):
        client.receive_data(f"{seq} DONE\n".encode())


def test_reply_to_unknown_sequence_is_the_arms_fault() -> None:
    client, _ = _pair()
    with pytest.raises(RemoteProtocolError, match="no open request"):
        client.receive_data(b"99 ACK\n")


def test_server_may_not_answer_done_without_ack() -> None:
    client, server = _pair()
    seq, data = client.send_request(Verb.PING)
    server.receive_data(data)
    with pytest.raises(LocalProtocolError):
        server.send_reply(Reply(seq, "DONE"))


def test_err_may_come_before_or_after_ack() -> None:
    client, server = _pair()
    a, da = client.send_request(Verb.PING)
    b, db = client.send_request(Verb.PING)
    server.receive_data(da + db)
    wire = server.send_reply(Reply(a, "ERR", ErrorCode.E_BUSY, "busy"))
    wire += server.send_reply(Reply(b, "ACK")) + server.send_reply(Reply(b, "ERR", ErrorCode.E_ESTOP, "stop"))
    phases = [e.phase for e in client.receive_data(wire) if isinstance(e, ReplyReceived)]
    assert phases == [RequestPhase.FAILED, RequestPhase.ACKED, RequestPhase.FAILED]
    assert client.pending == {}


def test_notices_reach_the_client_between_replies() -> None:
    client, server = _pair()
    seq, data = client.send_request(Verb.PING)
    server.receive_data(data)
    wire = server.send_reply(Reply(seq, "ACK")) + server.send_notice(Notice("EVT", "ESTOP"))
    events = client.receive_data(wire)
    assert isinstance(events[1], NoticeReceived) and events[1].notice.event == "ESTOP"


def test_client_rejects_overlong_line_from_arm() -> None:
    client, _ = _pair()
    with pytest.raises(RemoteProtocolError, match="limit"):
        client.receive_data(b"1 DONE " + b"x" * 300 + b"\n")


def test_bye_closes_and_eof_mid_line_is_reported() -> None:
    client, server = _pair()
    seq, data = client.send_request(Verb.BYE)
    server.receive_data(data)
    assert server.state is ConnState.CLOSING
    client.receive_data(server.send_reply(Reply(seq, "ACK")) + server.send_reply(Reply(seq, "DONE")))
    assert client.state is ConnState.CLOSING
    with pytest.raises(LocalProtocolError, match="closing"):
        client.send_request(Verb.PING)
    assert server.receive_eof() == [ConnectionClosed()]
    other = Connection(Role.SERVER)
    other.receive_data(b"1 PI")
    with pytest.raises(RemoteProtocolError):
        other.receive_eof()
    assert other.state is ConnState.CLOSED


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=600))
def test_server_never_raises_on_arbitrary_bytes(data: bytes) -> None:
    server = Connection(Role.SERVER)
    for ev in server.receive_data(data):
        if isinstance(ev, BadRequest):
            wire = ev.reply.serialize()
            assert b" ERR E_" in wire and len(wire) <= MAX_LINE_BYTES + 1
