#!/usr/bin/env python3
"""Check the zenohd configs in deploy/zenohd/ (run in CI; python3, stdlib only).

Usage: python3 deploy/check-configs.py [FILE.json5 ...]
       (no arguments: deploy/zenohd/gateway.json5 and deploy/zenohd/cloud.json5)

Each file must be valid JSON5. The `json5` package is used when it is
importable; otherwise a built-in parser for JSON5 (comments, unquoted keys,
single-quoted strings, trailing commas, hex/Infinity/NaN numbers) is used.

The two known files also get a few structural checks: the settings that the
deployment relies on (router mode, timestamping, the gateway's access-control
block that keeps full-scene images at home, mutual TLS on both ends of the
cloud link: the cloud's listener and the gateway's client certificate).
This does not replace zenohd's own schema check: `zenohd -c FILE` rejects
unknown keys.

Exit status: 0 all good, 1 a file failed, 2 usage or I/O error.
"""

import json
import math
import os
import sys

try:  # optional, not required
    import json5 as _json5  # type: ignore
except ImportError:  # pragma: no cover - depends on the machine
    _json5 = None


class ParseError(Exception):
    def __init__(self, msg, text, pos):
        line = text.count("\n", 0, pos) + 1
        col = pos - (text.rfind("\n", 0, pos) + 1) + 1
        super().__init__(f"line {line}, column {col}: {msg}")


_ID_START = set("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ_$")
_ID_PART = _ID_START | set("0123456789")
_ESCAPES = {"b": "\b", "f": "\f", "n": "\n", "r": "\r", "t": "\t", "v": "\v",
            "0": "\0", "'": "'", '"': '"', "\\": "\\", "/": "/"}


class Json5Parser:
    """A small recursive-descent JSON5 parser (ASCII identifiers only)."""

    def __init__(self, text):
        self.s = text
        self.i = 0

    def fail(self, msg, pos=None):
        raise ParseError(msg, self.s, self.i if pos is None else pos)

    def skip(self):
        s, n = self.s, len(self.s)
        while self.i < n:
            c = s[self.i]
            if c in " \t\r\n\ufeff\u00a0\u2028\u2029\v\f":
                self.i += 1
            elif s.startswith("//", self.i):
                j = s.find("\n", self.i)
                self.i = n if j < 0 else j + 1
            elif s.startswith("/*", self.i):
                j = s.find("*/", self.i + 2)
                if j < 0:
                    self.fail("unterminated /* comment")
                self.i = j + 2
            else:
                break

    def peek(self):
        return self.s[self.i] if self.i < len(self.s) else ""

    def parse(self):
        self.skip()
        v = self.value()
        self.skip()
        if self.i < len(self.s):
            self.fail(f"unexpected {self.s[self.i]!r} after the top-level value")
        return v

    def value(self):
        c = self.peek()
        if c == "{":
            return self.obj()
        if c == "[":
            return self.arr()
        if c in "\"'":
            return self.string()
        if c and (c in "+-.0123456789" or c in "IN"):
            return self.number()
        for word, val in (("true", True), ("false", False), ("null", None)):
            if self.s.startswith(word, self.i) and not self._id_char(self.i + len(word)):
                self.i += len(word)
                return val
        if not c:
            self.fail("unexpected end of input")
        self.fail(f"unexpected {c!r}")

    def _id_char(self, pos):
        return pos < len(self.s) and self.s[pos] in _ID_PART

    def obj(self):
        start = self.i
        self.i += 1
        out = {}
        while True:
            self.skip()
            c = self.peek()
            if c == "}":
                self.i += 1
                return out
            if not c:
                self.fail("unterminated object (opened here)", start)
            key_pos = self.i
            if c in "\"'":
                key = self.string()
            elif c in _ID_START:
                j = self.i
                while self._id_char(j):
                    j += 1
                key, self.i = self.s[self.i:j], j
            else:
                self.fail(f"expected a key or '}}', found {c!r}")
            if key in out:
                self.fail(f"duplicate key {key!r}", key_pos)
            self.skip()
            if self.peek() != ":":
                self.fail(f"expected ':' after key {key!r}")
            self.i += 1
            self.skip()
            out[key] = self.value()
            self.skip()
            c = self.peek()
            if c == ",":
                self.i += 1
            elif c == "}":
                self.i += 1
                return out
            else:
                self.fail(f"expected ',' or '}}' in object, found {c!r}" if c
                          else "unterminated object")

    def arr(self):
        start = self.i
        self.i += 1
        out = []
        while True:
            self.skip()
            c = self.peek()
            if c == "]":
                self.i += 1
                return out
            if not c:
                self.fail("unterminated array (opened here)", start)
            out.append(self.value())
            self.skip()
            c = self.peek()
            if c == ",":
                self.i += 1
            elif c == "]":
                self.i += 1
                return out
            else:
                self.fail(f"expected ',' or ']' in array, found {c!r}" if c
                          else "unterminated array")

    def string(self):
        q = self.s[self.i]
        start = self.i
        self.i += 1
        buf = []
        s, n = self.s, len(self.s)
        while True:
            if self.i >= n:
                self.fail("unterminated string", start)
            c = s[self.i]
            if c == q:
                self.i += 1
                return "".join(buf)
            if c == "\n":
                self.fail("newline in string (use \\n or a \\ line continuation)")
            if c == "\\":
                self.i += 1
                e = s[self.i] if self.i < n else ""
                if e in _ESCAPES:
                    buf.append(_ESCAPES[e])
                    self.i += 1
                elif e in "\n\u2028\u2029":
                    self.i += 1
                elif e == "\r":
                    self.i += 2 if s.startswith("\r\n", self.i) else 1
                elif e in "xu":
                    width = 2 if e == "x" else 4
                    digits = s[self.i + 1:self.i + 1 + width]
                    if len(digits) != width or any(d not in "0123456789abcdefABCDEF" for d in digits):
                        self.fail(f"bad \\{e} escape")
                    buf.append(chr(int(digits, 16)))
                    self.i += 1 + width
                elif e == "":
                    self.fail("unterminated string", start)
                else:
                    buf.append(e)
                    self.i += 1
            else:
                buf.append(c)
                self.i += 1

    def number(self):
        start = self.i
        s = self.s
        sign = 1
        if s[self.i] in "+-":
            sign = -1 if s[self.i] == "-" else 1
            self.i += 1
        for word, val in (("Infinity", math.inf), ("NaN", math.nan)):
            if s.startswith(word, self.i):
                self.i += len(word)
                return sign * val
        if s.startswith(("0x", "0X"), self.i):
            j = self.i + 2
            while j < len(s) and s[j] in "0123456789abcdefABCDEF":
                j += 1
            if j == self.i + 2:
                self.fail("bad hex number", start)
            v = int(s[self.i + 2:j], 16)
            self.i = j
            return sign * v
        j = self.i
        while j < len(s) and s[j] in "0123456789.eE+-":
            if s[j] in "+-" and s[j - 1] not in "eE":
                break
            j += 1
        text = s[self.i:j]
        if not text or text in (".",) or not any(ch.isdigit() for ch in text):
            self.fail("bad number", start)
        try:
            v = float(text) if any(ch in text for ch in ".eE") else int(text, 10)
        except ValueError:
            self.fail(f"bad number {s[start:j]!r}", start)
        if len(text) > 1 and text[0] == "0" and text[1].isdigit():
            self.fail("leading zeros are not allowed", start)
        self.i = j
        return sign * v


def parse_json5(text):
    if _json5 is not None:
        return _json5.loads(text)
    return Json5Parser(text).parse()


# --- structural checks --------------------------------------------------------

ALL_MESSAGES = {
    "put", "delete", "declare_subscriber", "query", "reply", "declare_queryable",
    "liveliness_token", "liveliness_query", "declare_liveliness_subscriber",
}
IMAGE_KEYS = "homeseek/*/edge/*/image/**"


def dig(cfg, path, default=None):
    cur = cfg
    for part in path.split("/"):
        if not isinstance(cur, dict) or part not in cur:
            return default
        cur = cur[part]
    return cur


def enabled_for_router(v):
    """A zenoh mode-dependent boolean: `true` or `{ router: true, ... }`."""
    return v is True or (isinstance(v, dict) and v.get("router") is True)


def check_common(cfg, problems):
    if cfg.get("mode") != "router":
        problems.append('mode must be "router"')
    if not enabled_for_router(dig(cfg, "timestamping/enabled")):
        problems.append("timestamping/enabled must be true (storages need timestamps)")


def check_gateway(cfg, problems):
    check_common(cfg, problems)
    if not any(str(e).startswith("tcp/") for e in dig(cfg, "listen/endpoints", []) or []):
        problems.append("listen/endpoints needs a tcp/ endpoint for home devices")
    if not any(str(e).startswith("tls/") for e in dig(cfg, "connect/endpoints", []) or []):
        problems.append("connect/endpoints needs the tls/ endpoint of the cloud router")
    # The cloud link is mutual TLS: the gateway must present its certificate.
    for k in ("root_ca_certificate", "connect_certificate", "connect_private_key"):
        if not dig(cfg, f"transport/link/tls/{k}"):
            problems.append(f"transport/link/tls/{k} is not set (the cloud link is mutual TLS)")
    if dig(cfg, "transport/link/tls/enable_mtls") is not True:
        problems.append(
            "transport/link/tls/enable_mtls must be true: zenoh's TLS client loads "
            "connect_certificate/connect_private_key only then, and without them the "
            "cloud router drops the link (\"peer sent no certificates\")"
        )
    acl = cfg.get("access_control")
    if not isinstance(acl, dict):
        problems.append("access_control block is missing")
        return
    if acl.get("enabled") is not True:
        problems.append("access_control/enabled must be true")
    if acl.get("default_permission", "deny") != "deny":
        problems.append('access_control/default_permission must be "deny"')
    rules = {r.get("id"): r for r in acl.get("rules", []) if isinstance(r, dict)}
    subjects = {s.get("id"): s for s in acl.get("subjects", []) if isinstance(s, dict)}
    for r in rules.values():
        bad = set(r.get("messages", [])) - ALL_MESSAGES
        if bad:
            problems.append(f"rule {r.get('id')!r}: unknown messages {sorted(bad)}")
        if r.get("permission") not in ("allow", "deny"):
            problems.append(f"rule {r.get('id')!r}: permission must be allow or deny")
    cloud_policy_rules = set()
    for p in acl.get("policies", []):
        for rid in p.get("rules", []):
            if rid not in rules:
                problems.append(f"policy {p.get('id')!r}: unknown rule {rid!r}")
        for sid in p.get("subjects", []):
            if sid not in subjects:
                problems.append(f"policy {p.get('id')!r}: unknown subject {sid!r}")
            elif "tls" in subjects[sid].get("link_protocols", []) or subjects[sid].get("cert_common_names"):
                cloud_policy_rules.update(p.get("rules", []))
    if not cloud_policy_rules:
        problems.append("no policy applies to a TLS / certificate subject (the cloud link)")
    denies_images = any(
        rules.get(rid, {}).get("permission") == "deny"
        and IMAGE_KEYS in rules[rid].get("key_exprs", [])
        and set(rules[rid].get("messages", [])) == ALL_MESSAGES
        and set(rules[rid].get("flows", ["ingress", "egress"])) == {"ingress", "egress"}
        for rid in cloud_policy_rules
    )
    if not denies_images:
        problems.append(f"the cloud policy must deny every message, both flows, on {IMAGE_KEYS}")
    for rid in cloud_policy_rules:
        r = rules.get(rid, {})
        if r.get("permission") == "allow" and any(k in ("**", "homeseek/**", "homeseek/*/**") for k in r.get("key_exprs", [])):
            problems.append(f"rule {rid!r} gives the cloud a whole-tree allow")


def check_cloud(cfg, problems):
    check_common(cfg, problems)
    if not any(str(e).startswith("tls/") for e in dig(cfg, "listen/endpoints", []) or []):
        problems.append("listen/endpoints needs a tls/ endpoint")
    for e in dig(cfg, "listen/endpoints", []) or []:
        if str(e).startswith("tcp/") and not str(e).startswith(("tcp/127.", "tcp/[::1]", "tcp/localhost")):
            problems.append(f"plain tcp listener {e!r} on the cloud host must be loopback only")
    if dig(cfg, "scouting/multicast/enabled") is not False:
        problems.append("scouting/multicast/enabled must be false")
    if dig(cfg, "scouting/gossip/enabled") is not False:
        problems.append("scouting/gossip/enabled must be false")
    if dig(cfg, "transport/link/tls/enable_mtls") is not True:
        problems.append("transport/link/tls/enable_mtls must be true")
    for k in ("root_ca_certificate", "listen_certificate", "listen_private_key"):
        if not dig(cfg, f"transport/link/tls/{k}"):
            problems.append(f"transport/link/tls/{k} is not set")


STRUCTURE = {"gateway.json5": check_gateway, "cloud.json5": check_cloud}


def main(argv):
    here = os.path.dirname(os.path.abspath(__file__))
    files = argv[1:] or [os.path.join(here, "zenohd", n) for n in ("gateway.json5", "cloud.json5")]
    if any(f in ("-h", "--help") for f in files):
        print(__doc__.strip())
        return 0
    parser = "json5 package" if _json5 is not None else "built-in JSON5 parser"
    failed = 0
    for path in files:
        try:
            with open(path, encoding="utf-8") as f:
                text = f.read()
        except OSError as e:
            print(f"ERROR {path}: cannot read: {e}", file=sys.stderr)
            return 2
        try:
            cfg = parse_json5(text)
        except (ParseError, ValueError) as e:
            print(f"ERROR {path}: not valid JSON5: {e}", file=sys.stderr)
            failed += 1
            continue
        if not isinstance(cfg, dict):
            print(f"ERROR {path}: the top-level value must be an object", file=sys.stderr)
            failed += 1
            continue
        problems = []
        check = STRUCTURE.get(os.path.basename(path))
        if check is not None:
            check(cfg, problems)
        if problems:
            failed += 1
            for p in problems:
                print(f"ERROR {path}: {p}", file=sys.stderr)
        else:
            # round-trip through json proves it is plain data
            json.dumps(cfg, allow_nan=True)
            what = "valid JSON5, structure ok" if check else "valid JSON5"
            print(f"ok    {path}: {what} ({parser})")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
