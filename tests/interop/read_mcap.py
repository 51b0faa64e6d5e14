#!/usr/bin/env python3
"""Check a `homeseek record` MCAP file with the official `mcap` reader.

    python3 tests/interop/read_mcap.py FILE.mcap [--expect-min N]

Written from keyexprs/WIRE.md ("Recordings") only:

- profile `homeseek`;
- one channel per key (topic = the key), message encoding `cbor`, no schema;
- channel metadata and a `homeseek` metadata record carry `wire_version`;
- every payload is a CBOR map with text keys and `v == 1`;
- log time is a zenoh HLC timestamp in UNIX ns.

Prints the message count per topic; exits 1 on any problem, or when there are
fewer than N messages; 2 when the file cannot be read at all.
"""

import argparse
import sys
from collections import Counter

import cbor2
from mcap.reader import make_reader

WIRE_VERSION = 1
# Plausible UNIX-ns log times: 2001-09-09 .. 2100-01-01.
MIN_NS = 1_000_000_000 * 1_000_000_000
MAX_NS = 4_102_444_800 * 1_000_000_000
MAX_PROBLEMS_SHOWN = 20


def _is_u(x):
    return isinstance(x, int) and not isinstance(x, bool) and x >= 0


def check_recording(path, expect_min=0):
    """Returns (problems: list[str], counts: Counter topic -> messages)."""
    problems = []
    counts = Counter()
    bad_channels = set()
    with open(path, "rb") as f:
        reader = make_reader(f)
        header = reader.get_header()
        if header.profile != "homeseek":
            problems.append(f"header profile is {header.profile!r}, expected 'homeseek'")

        seen_channels = {}
        for schema, channel, message in reader.iter_messages():
            if channel.id not in seen_channels:
                seen_channels[channel.id] = channel
                if channel.message_encoding != "cbor":
                    problems.append(
                        f"channel {channel.topic!r}: message_encoding "
                        f"{channel.message_encoding!r}, expected 'cbor'")
                    bad_channels.add(channel.id)
                if schema is not None or channel.schema_id != 0:
                    problems.append(
                        f"channel {channel.topic!r}: has schema id {channel.schema_id}, "
                        "expected no schema")
                wv = (channel.metadata or {}).get("wire_version")
                if wv != str(WIRE_VERSION):
                    problems.append(
                        f"channel {channel.topic!r}: metadata wire_version={wv!r}, "
                        f"expected '{WIRE_VERSION}'")
            counts[channel.topic] += 1
            where = f"{channel.topic!r} message #{counts[channel.topic]} (log_time {message.log_time})"
            if not (MIN_NS <= message.log_time <= MAX_NS):
                problems.append(f"{where}: log_time is not plausible UNIX ns")
            try:
                value = cbor2.loads(message.data)
            except Exception as e:  # noqa: BLE001 - any decode failure is a problem
                problems.append(f"{where}: payload is not CBOR ({type(e).__name__}: {e})")
                continue
            if not isinstance(value, dict):
                problems.append(f"{where}: payload is a CBOR {type(value).__name__}, expected a map")
                continue
            if not all(isinstance(k, str) for k in value):
                problems.append(f"{where}: map has non-text keys")
            v = value.get("v")
            if not (_is_u(v) and v == WIRE_VERSION):
                problems.append(f"{where}: v = {v!r}, expected {WIRE_VERSION}")

        homeseek_meta = [m for m in reader.iter_metadata() if m.name == "homeseek"]
        if not homeseek_meta:
            problems.append("no metadata record named 'homeseek'")
        for m in homeseek_meta:
            if m.metadata.get("wire_version") != str(WIRE_VERSION):
                problems.append(
                    f"metadata record 'homeseek': wire_version={m.metadata.get('wire_version')!r}, "
                    f"expected '{WIRE_VERSION}'")

    total = sum(counts.values())
    if total < expect_min:
        problems.append(f"{total} messages, expected at least {expect_min}")
    return problems, counts


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("file", help="the .mcap file")
    ap.add_argument("--expect-min", type=int, default=0, metavar="N",
                    help="fail when the file holds fewer than N messages")
    args = ap.parse_args(argv)
    try:
        problems, counts = check_recording(args.file, args.expect_min)
    except Exception as e:  # noqa: BLE001
        print(f"read_mcap: cannot read {args.file}: {type(e).__name__}: {e}", file=sys.stderr)
        return 2
    for topic in sorted(counts):
        print(f"{counts[topic]:8d}  {topic}")
    total = sum(counts.values())
    print(f"{total:8d}  total, {len(counts)} topics")
    for p in problems[:MAX_PROBLEMS_SHOWN]:
        print(f"PROBLEM: {p}")
    if len(problems) > MAX_PROBLEMS_SHOWN:
        print(f"... and {len(problems) - MAX_PROBLEMS_SHOWN} more problems")
    if problems:
        print(f"read_mcap: {len(problems)} problems")
        return 1
    print("read_mcap: ok")
    return 0


if __name__ == "__main__":
    sys.exit(main())
