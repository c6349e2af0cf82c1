"""JSON-lines protocol of the PWM board: framing, parsing and reply encoding.

One JSON object per line, UTF-8, ``\\n`` terminated, at most ``MAX_LINE`` bytes.
Host to board ``{"id": n, "cmd": "...", ...}``; board to host a reply
``{"id": n, "ok": true, ...}`` or ``{"id": n, "ok": false, "error": code, "msg": text}``
and events ``{"evt": name, ...}``.
"""

import json

PROTOCOL = 1
MAX_LINE = 256
COMMANDS = ("hello", "configure", "retune", "start", "stop", "status", "ping")


class ProtocolError(Exception):
    """A request that is refused: ``code`` is the error code sent to the host."""

    def __init__(self, code, msg, request_id=None):
        super().__init__(msg)
        self.code = code
        self.msg = msg
        self.request_id = request_id


class LineReader:
    """Splits a byte stream into lines; an oversized line yields ``None`` once."""

    def __init__(self, max_line=MAX_LINE):
        self.max_line = max_line
        self._buf = bytearray()
        self._overflow = False

    def feed(self, data):
        """Lines completed by ``data`` (bytes without the terminator, or None if too long)."""
        lines = []
        for byte in data:
            if byte == 10:
                if self._overflow:
                    lines.append(None)
                else:
                    lines.append(bytes(self._buf))
                self._buf = bytearray()
                self._overflow = False
            elif not self._overflow:
                self._buf.append(byte)
                if len(self._buf) > self.max_line:
                    self._overflow = True
                    self._buf = bytearray()
        return lines


def parse_request(line):
    """The request dict of one line; raises ProtocolError for anything malformed."""
    if line is None:
        raise ProtocolError("too_long", "line longer than %d bytes" % MAX_LINE)
    if line.endswith(b"\r"):
        line = line[:-1]
    try:
        text = line.decode("utf-8")
    except (UnicodeError, ValueError):
        raise ProtocolError("bad_json", "line is not UTF-8")
    try:
        request = json.loads(text)
    except (ValueError, TypeError):
        raise ProtocolError("bad_json", "line is not JSON")
    if not isinstance(request, dict):
        raise ProtocolError("bad_request", "request must be a JSON object")
    request_id = request.get("id")
    if not is_integer(request_id):
        raise ProtocolError("bad_request", "id must be an integer")
    cmd = request.get("cmd")
    if not isinstance(cmd, str):
        raise ProtocolError("bad_request", "cmd must be a string", request_id)
    if cmd not in COMMANDS:
        raise ProtocolError("unknown_cmd", "unknown cmd %r, allowed %s" % (cmd, ", ".join(COMMANDS)), request_id)
    return request


def is_integer(value):
    """True for a JSON integer (booleans excluded)."""
    return isinstance(value, int) and not isinstance(value, bool)


def is_number(value):
    """True for a JSON number (booleans excluded)."""
    return (isinstance(value, int) or isinstance(value, float)) and not isinstance(value, bool)


def number_field(request, name, low, high, default=None, integer=False):
    """Field ``name`` of ``request`` checked to lie in ``low..high``."""
    value = request.get(name, default)
    if value is None:
        raise ProtocolError("bad_value", "%s is required (%s..%s)" % (name, low, high), request["id"])
    if not (is_integer(value) if integer else is_number(value)) or not low <= value <= high:
        kind = "an integer" if integer else "a number"
        raise ProtocolError("bad_value", "%s=%r must be %s in %s..%s" % (name, value, kind, low, high), request["id"])
    return value


def encode(message):
    """One protocol line (bytes, with terminator) for a reply or event dict."""
    return (json.dumps(message) + "\n").encode("utf-8")


def reply(request_id, **fields):
    """A successful reply to request ``request_id``."""
    fields["id"] = request_id
    fields["ok"] = True
    return fields


def error_reply(error):
    """The error reply for a ProtocolError."""
    return {"id": error.request_id, "ok": False, "error": error.code, "msg": error.msg}


def event(name, **fields):
    """An unsolicited event."""
    fields["evt"] = name
    return fields
