#!/usr/bin/env python3
"""Interoperability test: a Python zenoh client against a real `homeseek gateway`.

    pip install -r tests/interop/requirements.txt
    python3 tests/interop/client.py --homeseek target/debug/homeseek

Written from the wire contract in keyexprs/WIRE.md only (not from the Rust
sources); the CLI flags come from `homeseek --help`. Where WIRE.md leaves
something open (e.g. which reason wins when a payload has two faults, or the
reason for a position beyond 1e6 m), the test only checks that the message is
rejected and counted once, not under which reason.
Prints one line per check and ends with `interop: N passed, M failed`; exits 0
only when nothing failed.
"""

import argparse
import hashlib
import hmac
import json
import math
import os
import queue
import shutil
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time
import traceback

import cbor2
import zenoh

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import read_mcap  # noqa: E402  (the recording checker next to this file)

HOME = "interop"
P = f"homeseek/{HOME}"
CAM_A = "py-cam-a"
CAM_B = "py-cam-b"
TAG = "book"
OTHER_TAG = "umbrella"  # only on the older event
CBOR = zenoh.Encoding.APPLICATION_CBOR
SEC = 1_000_000_000
READY_TIMEOUT_S = 30.0
WAIT_S = 15.0
QUERY_TIMEOUT_S = 5.0
FAMILY_MEMBER = "py-ann"
FAMILY_TOKEN = "5eca1ed0" * 8


class Fatal(Exception):
    """A check failed that later checks depend on."""


class Raw:
    """A payload that is not CBOR."""

    def __init__(self, data, err):
        self.data, self.err = data, err

    def __repr__(self):
        return f"<not CBOR ({self.err}): {self.data[:80]!r}>"


def decode(data):
    try:
        return cbor2.loads(data)
    except Exception as e:  # noqa: BLE001
        return Raw(data, f"{type(e).__name__}: {e}")


def enc_min(obj):
    """CBOR with floats in their shortest exact width (half/single/double)."""
    return cbor2.dumps(obj, canonical=True)


def enc_double(obj):
    """CBOR with every float as a double (cbor2's default)."""
    return cbor2.dumps(obj)


def is_u(x):
    return isinstance(x, int) and not isinstance(x, bool) and x >= 0


def short(x, n=400):
    s = repr(x)
    return s if len(s) <= n else s[:n] + "..."


class Checks:
    def __init__(self):
        self.passed = 0
        self.failed = []

    def check(self, name, ok, detail=""):
        if ok:
            self.passed += 1
            print(f"  ok    {name}", flush=True)
        else:
            self.failed.append(name)
            print(f"  FAIL  {name}" + (f": {detail}" if detail else ""), flush=True)
        return ok

    def require(self, name, ok, detail=""):
        if not self.check(name, ok, detail):
            raise Fatal(name)


def section(title):
    print(f"-- {title}", flush=True)


# ---------------------------------------------------------------- processes

def free_port():
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Gateway:
    def __init__(self, binary, port, db, logdir):
        self.binary, self.port, self.db, self.logdir = binary, port, db, logdir
        self.proc = None
        self.runs = 0
        self.log = None

    def family_file(self):
        """The gateway's family file, as `homeseek deploy add-member` writes it."""
        path = os.path.join(self.logdir, "family.json")
        with open(path, "w") as f:
            json.dump({"v": 1, "home": HOME, "members": [{"name": FAMILY_MEMBER, "token": FAMILY_TOKEN}]}, f)
        return path

    def start(self):
        self.runs += 1
        path = os.path.join(self.logdir, f"gateway-{self.runs}.log")
        self.log = open(path, "wb")
        env = dict(os.environ)
        env.setdefault("HOMESEEK_LOG", "info")
        self.proc = subprocess.Popen(
            [self.binary, "--home", HOME, "--listen", f"tcp/127.0.0.1:{self.port}",
             "--no-multicast", "gateway", "--db", self.db, "--family", self.family_file()],
            stdin=subprocess.DEVNULL, stdout=self.log, stderr=self.log, env=env)
        print(f"   gateway pid {self.proc.pid}, log {path}", flush=True)

    def alive(self):
        return self.proc is not None and self.proc.poll() is None

    def kill(self):
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGKILL)
            self.proc.wait(10)

    def stop(self):
        if self.proc is None:
            return
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(10)
        if self.log:
            self.log.close()
            self.log = None

    def tail(self, n=30):
        path = os.path.join(self.logdir, f"gateway-{self.runs}.log")
        try:
            with open(path, "rb") as f:
                return b"".join(f.readlines()[-n:]).decode(errors="replace")
        except OSError:
            return ""


# ---------------------------------------------------------------- zenoh

def open_session(port):
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    conf.insert_json5("listen/endpoints", json.dumps(["tcp/127.0.0.1:0"]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    # Keep retrying the gateway's endpoint (it is started just before, and
    # restarted later in the test) rather than failing.
    conf.insert_json5("connect/exit_on_failure", "false")
    conf.insert_json5("connect/timeout_ms", "-1")
    conf.insert_json5("connect/retry", json.dumps(
        {"period_init_ms": 100, "period_max_ms": 500, "period_increase_factor": 2}))
    return zenoh.open(conf)


def query(session, selector, payload=None, timeout=QUERY_TIMEOUT_S):
    """All replies: list of (kind 'ok'|'err', key or None, decoded payload, encoding)."""
    kwargs = {"timeout": timeout}
    if payload is not None:
        kwargs["payload"] = payload
        kwargs["encoding"] = CBOR
    out = []
    for r in session.get(selector, **kwargs):
        if r.ok is not None:
            out.append(("ok", str(r.ok.key_expr), decode(r.ok.payload.to_bytes()), str(r.ok.encoding)))
        else:
            out.append(("err", None, decode(r.err.payload.to_bytes()), str(r.err.encoding)))
    return out


def query_one(t, name, session, selector, payload=None, timeout=QUERY_TIMEOUT_S):
    """Exactly one reply; returns (kind, key, value, encoding) or None (check failed)."""
    replies = query(session, selector, payload, timeout)
    if not t.check(f"{name}: exactly one reply", len(replies) == 1,
                   f"got {len(replies)}: {short(replies)}"):
        return None
    return replies[0]


def alive_keys(session, keyexpr, timeout=1.0):
    keys = []
    for r in session.liveliness().get(keyexpr, timeout=timeout):
        if r.ok is not None:
            keys.append(str(r.ok.key_expr))
    return keys


def wait_until(pred, timeout, period=0.1):
    """Polls pred() until truthy or timeout; returns its last value."""
    deadline = time.monotonic() + timeout
    while True:
        v = pred()
        if v or time.monotonic() >= deadline:
            return v
        time.sleep(period)


def get_stats(session):
    try:
        replies = query(session, f"{P}/store/stats", timeout=2.0)
    except Exception:  # noqa: BLE001
        return None
    for kind, _key, value, _enc in replies:
        if kind == "ok" and isinstance(value, dict):
            return value
    return None


def rejected_of(stats):
    r = stats.get("rejected") if isinstance(stats, dict) else None
    return dict(r) if isinstance(r, dict) else {}


# ---------------------------------------------------------------- messages

def object_event(node, local_id, stamp_ns, tags, position, **extra):
    ev = {
        "v": 1,
        "node": node,
        "local_id": local_id,
        "stamp_ns": stamp_ns,
        "tags": [{"tag": tg, "score": sc} for tg, sc in tags],
        "roo": {"x": 10, "y": 20, "w": 64, "h": 48},
        "position_m": position,
    }
    ev.update(extra)
    return ev


def f32(x):
    return struct.unpack("<f", struct.pack("<f", x))[0]


LOCATION_FIELDS = {
    "v": is_u,
    "tag": lambda x: isinstance(x, str),
    "event_id": is_u,
    "stamp_ns": is_u,
    "tags": lambda x: isinstance(x, list) and all(isinstance(s, str) for s in x),
    "sightings": lambda x: isinstance(x, list) and all(
        isinstance(s, dict) and isinstance(s.get("node"), str) and is_u(s.get("local_id")) for s in x),
    "source": lambda x: x in ("tracking", "search", "cloud"),
    "kind": lambda x: x in ("placed", "taken"),
    "received_ns": is_u,
    "confirmed": lambda x: isinstance(x, bool),
    "invalid": lambda x: isinstance(x, bool),
}


def location_shape(loc):
    """Problems with a Location's fields and types (WIRE.md "Location")."""
    if not isinstance(loc, dict):
        return [f"not a map: {short(loc)}"]
    probs = []
    for f, ok in LOCATION_FIELDS.items():
        if f not in loc:
            probs.append(f"missing {f}")
        elif not ok(loc[f]):
            probs.append(f"bad {f}={short(loc[f], 80)}")
    if loc.get("v") != 1:
        probs.append(f"v={loc.get('v')!r}")
    pos = loc.get("position_m", "absent")
    if pos == "absent":
        probs.append("missing position_m")
    elif pos is not None and not (isinstance(pos, list) and len(pos) == 3 and all(
            isinstance(c, (int, float)) and not isinstance(c, bool) for c in pos)):
        probs.append(f"bad position_m={short(pos, 80)}")
    if loc.get("retired_ns") is not None and not is_u(loc.get("retired_ns")):
        probs.append(f"bad retired_ns={loc.get('retired_ns')!r}")
    place = loc.get("place")
    if place is not None and not (isinstance(place, str) and len(place.encode()) <= 256):
        probs.append(f"bad place={short(place, 80)}")
    since = loc.get("taken_since")
    if since is not None and not (
            isinstance(since, dict) and is_u(since.get("event_id")) and is_u(since.get("stamp_ns"))
            and isinstance(since.get("nodes"), list) and len(since["nodes"]) <= 32):
        probs.append(f"bad taken_since={short(since, 80)}")
    return probs


def sightings_set(loc):
    return {(s.get("node"), s.get("local_id")) for s in loc.get("sightings", []) if isinstance(s, dict)}


def close3(a, b, eps=1e-6):
    return (isinstance(a, list) and isinstance(b, list) and len(a) == len(b) == 3
            and all(abs(float(x) - float(y)) <= eps for x, y in zip(a, b)))


# ---------------------------------------------------------------- the test

class Interop:
    def __init__(self, t, binary, workdir, record):
        self.t = t
        self.binary = binary
        self.workdir = workdir
        self.record = record
        self.port = free_port()
        self.gw = Gateway(binary, self.port, os.path.join(workdir, "store.db"), workdir)
        self.session = None
        self.pubs = {}
        self.feedback_q = queue.Queue()
        self.recorder = None
        self.rec_path = os.path.join(workdir, "rec.mcap")
        self.t0_ns = time.time_ns()

    # ---- helpers bound to the session

    def wait_gateway(self, label):
        t = self.t
        keys = wait_until(lambda: (not self.gw.alive()) or alive_keys(self.session, f"{P}/nodes/gateway/*"),
                          READY_TIMEOUT_S, 0.2)
        t.require(f"{label}: gateway process running", self.gw.alive(),
                  f"exit code {self.gw.proc.poll()}; log:\n{self.gw.tail()}")
        t.require(f"{label}: gateway liveliness token visible within {READY_TIMEOUT_S:.0f} s",
                  bool(keys), f"log:\n{self.gw.tail()}")
        t.check(f"{label}: token key is {P}/nodes/gateway/gateway",
                f"{P}/nodes/gateway/gateway" in keys, f"got {keys}")
        # Our puts only reach the store once its subscriber is known here, and
        # gets only once its queryables are: wait for both (bounded).
        matched = wait_until(lambda: all(p.matching_status.matching for p in self.pubs.values()),
                             WAIT_S, 0.05)
        t.require(f"{label}: store subscribes to edge/<node>/event", matched)
        stats = wait_until(lambda: get_stats(self.session), WAIT_S, 0.1)
        t.require(f"{label}: store/stats answers", stats is not None)
        return stats

    def put(self, node, payload):
        self.pubs[node].put(payload)

    def wait_stats(self, pred, timeout=WAIT_S):
        """Polls store/stats until pred(stats); returns the last stats seen."""
        last = [None]

        def step():
            s = get_stats(self.session)
            if s is not None:
                last[0] = s
            return s is not None and pred(s)

        wait_until(step, timeout, 0.05)
        return last[0]

    def expect_err(self, name, selector, error, param=None, payload=None):
        t = self.t
        r = query_one(t, name, self.session, selector, payload)
        if r is None:
            return None
        kind, _key, value, encoding = r
        if not t.check(f"{name}: reply_err", kind == "err", f"got {kind}: {short(value)}"):
            return value
        t.check(f"{name}: ErrorReply is a CBOR map with v=1",
                isinstance(value, dict) and value.get("v") == 1, short(value))
        t.check(f"{name}: ErrorReply encoding application/cbor", encoding.startswith("application/cbor"),
                encoding)
        if isinstance(value, dict):
            t.check(f"{name}: error == {error!r}", value.get("error") == error,
                    f"observed error={value.get('error')!r}, full reply {short(value)}")
            if param is not None:
                t.check(f"{name}: param == {param!r}", value.get("param") == param,
                        f"observed param={value.get('param')!r}, full reply {short(value)}")
            t.check(f"{name}: reason is text", isinstance(value.get("reason"), str), short(value))
        return value

    def get_location(self, name, selector):
        t = self.t
        r = query_one(t, name, self.session, selector)
        if r is None:
            return None
        kind, key, value, encoding = r
        if not t.check(f"{name}: reply is ok (a Location)", kind == "ok", f"got {kind}: {short(value)}"):
            return None
        t.check(f"{name}: encoding application/cbor", encoding.startswith("application/cbor"), encoding)
        probs = location_shape(value)
        t.check(f"{name}: Location fields and types", not probs, f"{probs} in {short(value)}")
        return value if isinstance(value, dict) else None

    # ---- phases

    def run(self):
        t = self.t
        section("start the gateway and connect")
        self.gw.start()
        self.session = open_session(self.port)
        for node in (CAM_A, CAM_B):
            self.pubs[node] = self.session.declare_publisher(
                f"{P}/edge/{node}/event", encoding=CBOR,
                congestion_control=zenoh.CongestionControl.BLOCK)
        stats0 = self.wait_gateway("first start")
        t.check("stats: StoreStats shape", self.stats_shape(stats0), short(stats0))
        t.check("stats: fresh store has 0 events", stats0.get("events") == 0, short(stats0))

        # WIRE.md: declare the token *after* the feedback subscriber.
        self.fb_sub = self.session.declare_subscriber(
            f"{P}/edge/{CAM_A}/feedback",
            lambda s: self.feedback_q.put((str(s.key_expr), s.payload.to_bytes(), str(s.encoding))))
        self.token = self.session.liveliness().declare_token(f"{P}/nodes/edge/{CAM_A}")

        if self.record:
            self.start_recorder()

        self.events_and_merge()
        self.queries()
        self.family()
        self.feedback()
        self.history()
        if self.recorder is not None:
            self.stop_recorder()
        # After the recording: it puts garbage on the session's keys.
        self.team()
        self.cloud()
        self.garbage()
        self.restart()

    def cloud(self):
        """The cloud tier (WIRE.md, "Cloud tier"): a worker process on the
        home's keys; labelled samples uploaded and acknowledged, a crop
        recognised, a scene refused, a model trained, announced and fetched."""
        t = self.t
        section("cloud tier: a worker, samples, a crop, a model")
        data = os.path.join(self.workdir, "cloud-data")
        log = open(os.path.join(self.workdir, "cloud-worker.log"), "wb")
        worker = subprocess.Popen(
            [self.binary, "--home", HOME, "--connect", f"tcp/127.0.0.1:{self.port}",
             "--no-multicast", "cloud", "serve", "--worker", "pyw", "--data", data,
             "--retrain-every", "off"],
            stdin=subprocess.DEVNULL, stdout=log, stderr=log)
        try:
            self.cloud_with_worker()
        finally:
            worker.terminate()
            try:
                worker.wait(10)
            except subprocess.TimeoutExpired:
                worker.kill()
                worker.wait(10)
            log.close()

    def cloud_with_worker(self):
        t = self.t
        keys = wait_until(lambda: alive_keys(self.session, f"{P}/cloud/workers/*"), READY_TIMEOUT_S, 0.2)
        t.require("cloud: the worker's token cloud/workers/pyw", f"{P}/cloud/workers/pyw" in (keys or []),
                  f"got {keys}")
        photos = "/usr/share/doc/opencv-doc/examples/data"
        with open(os.path.join(photos, "HappyFish.jpg"), "rb") as f:
            fish = f.read()
        with open(os.path.join(photos, "blox.jpg"), "rb") as f:
            blox = f.read()
        now = time.time_ns()
        up = {"v": 1, "node": "pycam", "samples": [
            {"id": 1, "tag": "fish", "stamp_ns": now, "jpeg": fish},
            {"id": 2, "tag": "blocks", "stamp_ns": now, "jpeg": blox}]}
        # Every worker of the home serves the samples key: a get may reach
        # several; one acknowledgement is enough.
        acks = [r for r in query(self.session, f"{P}/cloud/samples/pycam", enc_min(up), 30.0) if r[0] == "ok"]
        t.require("cloud: samples acknowledged", len(acks) >= 1, short(acks))
        ack = acks[0][2]
        t.check("cloud: CloudSamplesAck names the node, the worker and every id",
                isinstance(ack, dict) and ack.get("node") == "pycam" and ack.get("worker") == "pyw"
                and ack.get("ids") == [1, 2], short(ack))
        t.check("cloud: both samples new, two held", ack.get("new") == 2 and ack.get("held") == 2, short(ack))
        again = [r for r in query(self.session, f"{P}/cloud/samples/pycam", enc_min(up), 30.0) if r[0] == "ok"]
        t.check("cloud: the same upload again is all duplicates",
                len(again) >= 1 and again[0][2].get("new") == 0 and again[0][2].get("held") == 2, short(again))
        wrong = dict(up, node="other")
        self.expect_err("cloud: samples whose node is not the key's", f"{P}/cloud/samples/pycam",
                        "bad_payload", param="node", payload=enc_min(wrong))
        crop = {"v": 1, "node": "pycam", "local_id": 9, "roo": {"x": 0, "y": 0, "w": 259, "h": 194},
                "jpeg": fish}
        r = query_one(t, "cloud: recognise a crop", self.session, f"{P}/cloud/recognise/pyw", enc_min(crop), 30.0)
        if r is not None and t.check("cloud: CloudAnswer is ok", r[0] == "ok", short(r)):
            a = r[2]
            t.check("cloud: CloudAnswer fields and types",
                    isinstance(a, dict) and a.get("v") == 1 and a.get("worker") == "pyw"
                    and all(is_u(a.get(k)) for k in ("inliers", "runner_up", "compared", "keypoints")),
                    short(a))
            t.check("cloud: the crop is the fish, by verified matches",
                    a.get("tag") == "fish" and a.get("inliers", 0) >= 8 and a.get("compared") == 2, short(a))
        scene = dict(crop, roo={"x": 10, "y": 10, "w": 40, "h": 30})
        self.expect_err("cloud: a scene sent as a crop", f"{P}/cloud/recognise/pyw", "bad_payload",
                        param="jpeg", payload=enc_min(scene))
        # A node asks for its model (none yet: no reply), and so is trained for.
        t.check("cloud: no model yet, no reply",
                query(self.session, f"{P}/cloud/models/pycam", None, 5.0) == [])
        ready = queue.Queue()
        sub = self.session.declare_subscriber(f"{P}/cloud/model-ready/pycam",
                                              lambda s: ready.put(decode(s.payload.to_bytes())))
        r = query_one(t, "cloud: retrain", self.session, f"{P}/cloud/retrain/pyw", enc_min({"v": 1}), 120.0)
        if r is not None and t.check("cloud: CloudRetrained is ok", r[0] == "ok", short(r)):
            models = r[2].get("models") if isinstance(r[2], dict) else None
            t.check("cloud: one model for pycam, version 1, on 2 samples, 2 objects",
                    isinstance(models, list) and len(models) == 1 and models[0].get("node") == "pycam"
                    and models[0].get("version") == 1 and models[0].get("samples") == 2
                    and models[0].get("clusters") == 2 and is_u(models[0].get("bytes")), short(r[2]))
        try:
            note = ready.get(timeout=WAIT_S)
        except queue.Empty:
            note = None
        t.check("cloud: CloudModelReady announces version 1",
                isinstance(note, dict) and note.get("node") == "pycam" and note.get("version") == 1, short(note))
        sub.undeclare()
        r = query_one(t, "cloud: fetch the model", self.session, f"{P}/cloud/models/pycam?after=0", None, 10.0)
        if r is not None and t.check("cloud: CloudModel is ok", r[0] == "ok", short(r)):
            m = r[2]
            t.check("cloud: CloudModel fields", isinstance(m, dict) and m.get("node") == "pycam"
                    and m.get("version") == 1 and is_u(m.get("trained_ns")) and m.get("samples") == 2
                    and isinstance(m.get("model"), bytes), short(m, 200))
            f = decode(m.get("model", b""))
            t.check("cloud: the model file is a homeseek-dualcam-model of cloud_version 1",
                    isinstance(f, dict) and f.get("format") == "homeseek-dualcam-model"
                    and f.get("cloud_version") == 1 and len(f.get("clusters", [])) == 2,
                    short({k: f.get(k) for k in ("format", "version", "cloud_version")} if isinstance(f, dict) else f))
        t.check("cloud: a node holding version 1 gets no reply",
                query(self.session, f"{P}/cloud/models/pycam?after=1", None, 5.0) == [])
        self.expect_err("cloud: after that is not a version", f"{P}/cloud/models/pycam?after=soon",
                        "bad_parameter", param="after")

    def team(self):
        """Tier 3 (WIRE.md, "Team search"): two simulated PTZ agents search as a
        team; every session message is read and checked against the contract,
        the session's log is asked for mid-search, and garbage on a session key
        leaves the agents searching."""
        t = self.t
        section("team search: intents, looks, poses, beliefs and the log")
        got = queue.Queue()
        sub = self.session.declare_subscriber(
            f"{P}/search/*/*/*", lambda s: got.put((str(s.key_expr), s.payload.to_bytes())))
        log = open(os.path.join(self.workdir, "sim.log"), "wb")
        sim = subprocess.Popen(
            [self.binary, "--home", HOME, "--connect", f"tcp/127.0.0.1:{self.port}",
             "--no-multicast", "sim", "--map", "lpr-1", "--seed", "3", "--speedup", "20",
             "--agent", "ptz-evi-d100@0=py-ptz-sw", "--agent", "ptz-evi-d100@3=py-ptz-ne"],
            stdin=subprocess.DEVNULL, stdout=log, stderr=log)
        try:
            up = wait_until(lambda: len(alive_keys(self.session, f"{P}/agents/*")) >= 2, 120)
            if not t.check("team: two agents up", up, short(alive_keys(self.session, f"{P}/agents/*"))):
                return
            answer = {}

            def ask():
                answer["replies"] = query(self.session, f"{P}/search/book?wait_s=120;look=true", timeout=150)

            asker = threading.Thread(target=ask)
            asker.start()
            seen = {"poim": [], "orm": [], "pose": [], "belief": [], "leave": []}
            sid = None
            bad_sent = False
            after_bad = 0
            deadline = time.monotonic() + 150
            while asker.is_alive() and time.monotonic() < deadline:
                try:
                    key, data = got.get(timeout=0.2)
                except queue.Empty:
                    continue
                parts = key.split("/")
                # homeseek/<home>/search/<search_id>/<kind>/<agent>
                kind = parts[4] if len(parts) == 6 else None
                if kind not in seen:
                    continue
                if parts[5].startswith("py-bad"):
                    continue
                sid = int(parts[3])
                seen[kind].append((parts[5], data))
                if kind == "orm" and bad_sent:
                    after_bad += 1
                if kind == "orm" and not bad_sent:
                    looks = query(self.session, f"{P}/search/{sid}/looks")
                    ok = [v for k, _, v, _ in looks if k == "ok"]
                    t.check("team: the log answers mid-search with TeamLooks",
                            len(ok) == 1 and isinstance(ok[0], dict) and ok[0].get("search_id") == sid
                            and all(self.look_shape(l) == [] for l in ok[0].get("looks", [])),
                            short(looks))
                    # Garbage, a wrong version and a field out of range on the session's keys.
                    self.session.put(f"{P}/search/{sid}/orm/py-bad", b"\xff\x00garbage", encoding=CBOR)
                    wrong = cbor2.loads(data)
                    wrong["v"] = 99
                    wrong["agent"] = "py-bad"
                    self.session.put(f"{P}/search/{sid}/orm/py-bad", cbor2.dumps(wrong), encoding=CBOR)
                    far = cbor2.loads(data)
                    far["agent"] = "py-bad"
                    far["view"]["zoom01"] = 7.5
                    self.session.put(f"{P}/search/{sid}/orm/py-bad", cbor2.dumps(far), encoding=CBOR)
                    self.session.put(f"{P}/search/{sid}/poim/py-bad", cbor2.dumps({"v": 1}), encoding=CBOR)
                    bad_sent = True
            asker.join(5)
            replies = answer.get("replies", [])
            notices = [v for k, _, v, _ in replies if k == "ok"]
            t.check("team: search/book ends with one Notice", len(notices) == 1
                    and isinstance(notices[0], dict) and notices[0].get("tier") in (2, 3), short(replies))
            for kind in ("poim", "orm"):
                t.check(f"team: {kind} messages were published", len(seen[kind]) > 0, short(seen[kind]))
            probs = [p for _, d in seen["poim"] for p in self.intent_shape(cbor2.loads(d))]
            t.check("team: TeamIntent fields and types", not probs, short(probs))
            probs = [p for _, d in seen["orm"] for p in self.look_shape(cbor2.loads(d))]
            t.check("team: TeamLook fields and types", not probs, short(probs))
            sizes = [len(d) for _, d in seen["orm"] + seen["poim"]]
            t.check("team: intents and looks are a few hundred bytes",
                    sizes and max(sizes) < 1024, f"sizes {min(sizes or [0])}..{max(sizes or [0])} bytes")
            print(f"   team: {len(seen['orm'])} looks, {len(seen['poim'])} intents, "
                  f"{min(sizes or [0])}..{max(sizes or [0])} bytes each", flush=True)
            for _, d in seen["pose"]:
                p = cbor2.loads(d)
                t.check("team: AgentPose fields and types", p.get("v") == 1 and len(p.get("position_m", [])) == 3
                        and isinstance(p.get("radius_m"), float), short(p))
                break
            for _, d in seen["belief"]:
                b = cbor2.loads(d)
                t.check("team: BeliefSnapshot is nx × ny bytes within 64 KiB",
                        isinstance(b.get("mass"), bytes) and len(b["mass"]) == b.get("nx", 0) * b.get("ny", 0)
                        and len(d) <= 65 * 1024, f"{len(d)} bytes, nx {b.get('nx')} ny {b.get('ny')}")
                break
            t.check("team: garbage on the session's keys left the agents searching",
                    after_bad > 0 or any(n.get("found") for n in notices if isinstance(n, dict)),
                    f"{after_bad} looks after the garbage")
        finally:
            sub.undeclare()
            sim.terminate()
            try:
                sim.wait(20)
            except subprocess.TimeoutExpired:
                sim.kill()
            log.close()

    @staticmethod
    def view_shape(v, where):
        probs = []
        if not isinstance(v, dict):
            return [f"{where}: not a map"]
        if not (isinstance(v.get("eye_m"), list) and len(v["eye_m"]) == 3
                and all(isinstance(x, float) for x in v["eye_m"])):
            probs.append(f"{where}.eye_m")
        for f in ("centre", "half_cells"):
            if not is_u(v.get(f)):
                probs.append(f"{where}.{f}")
        if not (isinstance(v.get("zoom01"), float) and 0.0 <= v["zoom01"] <= 1.0):
            probs.append(f"{where}.zoom01")
        if "max_height_m" in v and not isinstance(v["max_height_m"], float):
            probs.append(f"{where}.max_height_m")
        return probs

    @staticmethod
    def detection_shape(d, where):
        if not isinstance(d, dict):
            return [f"{where}: not a map"]
        return [f"{where}.{f}" for f in ("pd_max", "full_range_m", "zero_range_m", "zoom_penalty",
                                         "dark_factor", "false_alarm")
                if not isinstance(d.get(f), float)]

    def intent_shape(self, m):
        probs = []
        if not isinstance(m, dict) or m.get("v") != 1:
            return ["v"]
        for f in ("search_id", "seq", "stamp_ns"):
            if not is_u(m.get(f)):
                probs.append(f)
        if not isinstance(m.get("agent"), str):
            probs.append("agent")
        if not isinstance(m.get("for_s"), float):
            probs.append("for_s")
        return probs + self.view_shape(m.get("view"), "view") + self.detection_shape(m.get("detection"), "detection")

    def look_shape(self, m):
        if not isinstance(m, dict):
            return ["not a map"]
        probs = []
        if m.get("outcome") not in ("miss", "hit", "found"):
            probs.append("outcome")
        if m.get("outcome") == "found" and len(m.get("position_m", [])) != 3:
            probs.append("position_m")
        base = {k: v for k, v in m.items() if k not in ("outcome", "position_m")}
        base["for_s"] = 0.0
        if "v" not in base:
            base["v"] = 1  # inside TeamLooks, looks are plain maps
        return probs + self.intent_shape(base)

    @staticmethod
    def stats_shape(s):
        if not isinstance(s, dict) or s.get("v") != 1:
            return False
        for f in ("events", "global_events", "tags", "merges", "duplicates", "feedback",
                  "pending_feedback", "unknown_fields"):
            if not is_u(s.get(f)):
                return False
        return isinstance(s.get("rejected"), dict) and all(
            isinstance(k, str) and is_u(v) for k, v in s["rejected"].items())

    def events_and_merge(self):
        t = self.t
        section("publish ObjectEvents (two nodes that merge, one older)")
        now = time.time_ns()
        self.T = (now - 30 * SEC) // 2 * 2  # even, so the mean of T and T+2 s is exact
        self.T_old = self.T - 120 * SEC
        # py-cam-a, older, elsewhere: int coordinates, int score.
        self.ev_old = object_event(CAM_A, 1, self.T_old, [(TAG, 1), (OTHER_TAG, 0.5)], [3, 1, 0])
        # py-cam-a: ints, half and single floats (shortest encoding), an unknown field.
        self.pos_a = [1, 2.25, f32(0.8)]
        self.ev_a = object_event(CAM_A, 2, self.T, [(TAG, 1), ("tv_remote", 0.5)], self.pos_a,
                                 kind="placed", source="tracking",
                                 future_field={"nested": [1, 2, 3], "note": "ignore me"})
        # py-cam-b, 2 s later, 0.21 m away, shares only `book`; doubles; optional fields null.
        self.pos_b = [1.1, 2.1, 0.9]
        self.ev_b = object_event(CAM_B, 1, self.T + 2 * SEC, [(TAG, 0.75), ("key-ring", 0.25)],
                                 self.pos_b, kind=None, source=None, placed_local_id=None)
        b_old, b_a, b_b = enc_min(self.ev_old), enc_min(self.ev_a), enc_double(self.ev_b)
        # Self-checks that the test really sends the number widths it claims to.
        t.check("encoding: event A holds a half float (0xf9)", b"\xf9" in b_a and cbor2.loads(b_a) == self.ev_a)
        t.check("encoding: event A holds a single float (0xfa)", b"\xfa" in b_a)
        t.check("encoding: event A position x is a CBOR integer", cbor2.loads(b_a)["position_m"][0] == 1
                and isinstance(cbor2.loads(b_a)["position_m"][0], int))
        t.check("encoding: event B uses doubles (0xfb)", b"\xfb" in b_b)
        dist = math.dist(self.pos_a, self.pos_b)
        t.check(f"precondition: A and B are {dist:.3f} m apart (< 0.3)", dist < 0.3)

        self.put(CAM_A, b_old)
        self.put(CAM_A, b_a)
        self.put(CAM_B, b_b)
        self.put(CAM_A, b_a)  # a repeated (node, local_id): a duplicate
        self.published = 3
        s = self.wait_stats(lambda s: s.get("events", 0) >= self.published and s.get("duplicates", 0) >= 1)
        t.require(f"stats: events reaches {self.published}",
                  s is not None and s.get("events") == self.published, short(s))
        t.check("stats: global_events == 2 (A+B merged, the older apart)", s.get("global_events") == 2, short(s))
        t.check("stats: merges == 1", s.get("merges") == 1, short(s))
        t.check("stats: duplicates == 1", s.get("duplicates") == 1, short(s))
        t.check("stats: unknown_fields >= 1 (future_field)", s.get("unknown_fields", 0) >= 1, short(s))
        t.check("stats: nothing rejected", sum(rejected_of(s).values()) == 0, short(s))
        self.stats_after_events = s

    def queries(self):
        t = self.t
        section(f"objects/{TAG}: one merged Location")
        loc = self.get_location(f"get objects/{TAG}", f"{P}/objects/{TAG}")
        t.require(f"objects/{TAG} answered", loc is not None)
        self.merged = loc
        t.check("merged: tag", loc.get("tag") == TAG, short(loc))
        t.check("merged: both sightings", sightings_set(loc) == {(CAM_A, 2), (CAM_B, 1)},
                f"observed sightings={loc.get('sightings')!r}")
        t.check("merged: tags = intersection ['book']", sorted(loc.get("tags", [])) == [TAG],
                f"observed tags={loc.get('tags')!r}")
        t.check("merged: stamp_ns = mean", loc.get("stamp_ns") == self.T + SEC,
                f"observed {loc.get('stamp_ns')}, expected {self.T + SEC}")
        mean = [(a + b) / 2 for a, b in zip(self.pos_a, self.pos_b)]
        t.check("merged: position_m = mean (1e-6)", close3(loc.get("position_m"), mean),
                f"observed {loc.get('position_m')!r}, expected {mean!r}")
        t.check("merged: source tracking, kind placed", loc.get("source") == "tracking"
                and loc.get("kind") == "placed", short(loc))
        t.check("merged: not confirmed, not invalid, not retired",
                loc.get("confirmed") is False and loc.get("invalid") is False
                and loc.get("retired_ns") is None, short(loc))
        now = time.time_ns()
        t.check("merged: received_ns is the store's recent reception time",
                self.t0_ns - 5 * SEC <= loc.get("received_ns", 0) <= now + 5 * SEC,
                f"received_ns={loc.get('received_ns')}, test ran {self.t0_ns}..{now}")

        section("selector parameters on objects/<tag>")
        old = self.get_location("before=T: the older event", f"{P}/objects/{TAG}?before={self.T}")
        if old:
            t.check("before=T: older event's sighting", sightings_set(old) == {(CAM_A, 1)}, short(old))
            t.check("before=T: older position", close3(old.get("position_m"), [3, 1, 0]), short(old))
            t.check("before=T: stamp", old.get("stamp_ns") == self.T_old, short(old))
            t.check("before=T: tags book+umbrella", sorted(old.get("tags", [])) == [TAG, OTHER_TAG], short(old))
            t.check("before=T: distinct event_id", old.get("event_id") != loc.get("event_id"), short(old))
            self.old_event_id = old.get("event_id")
        after = self.get_location("after=T: the merged event", f"{P}/objects/{TAG}?after={self.T}")
        if after:
            t.check("after=T: same event as the plain get", after == loc, f"{short(after)} vs {short(loc)}")
        und = self.get_location("_zenoh parameter ignored", f"{P}/objects/{TAG}?_interop=1")
        if und:
            t.check("_zenoh parameter: same answer", und == loc)
        self.expect_err("unknown parameter", f"{P}/objects/{TAG}?colour=red", "bad_parameter", "colour")
        self.expect_err("malformed after", f"{P}/objects/{TAG}?after=yesterday", "bad_parameter", "after")
        self.expect_err("repeated before", f"{P}/objects/{TAG}?before=1;before=2", "bad_parameter", "before")
        self.expect_err("unknown tag", f"{P}/objects/never_seen_tag", "unknown_tag")

        section("objects/*: one Location per known tag")
        replies = query(self.session, f"{P}/objects/*")
        oks = {key: value for kind, key, value, _ in replies if kind == "ok"}
        t.check("objects/*: a reply on objects/book equal to the direct answer",
                oks.get(f"{P}/objects/{TAG}") == loc, short(replies))
        t.check("objects/*: a reply on objects/umbrella", f"{P}/objects/{OTHER_TAG}" in oks, short(sorted(oks)))
        t.check("objects/*: every reply's tag matches its key",
                all(isinstance(v, dict) and k == f"{P}/objects/{v.get('tag')}" for k, v in oks.items()),
                short(oks))

    def family(self):
        """WIRE.md, FamilyAuth: a family member's search, signed as the contract
        says (HMAC-SHA256 keyed with the token's 32 bytes), is answered with a
        Notice; a wrong signature and a repeat are `unauthorised`."""
        t = self.t
        section(f"family/search/{TAG}: a signed request")
        params = "wait_s=5"

        def auth(token_hex, stamp_ns, tag=TAG):
            text = f"homeseek family search v1\n{HOME}\n{tag}\n{FAMILY_MEMBER}\n{stamp_ns}\n{params}"
            mac = hmac.new(bytes.fromhex(token_hex), text.encode(), hashlib.sha256).hexdigest()
            return cbor2.dumps({"v": 1, "member": FAMILY_MEMBER, "stamp_ns": stamp_ns, "mac": mac})

        sel = f"{P}/family/search/{TAG}?{params}"
        good = auth(FAMILY_TOKEN, time.time_ns())
        replies = query(self.session, sel, good, timeout=20.0)
        ok = [value for kind, _key, value, _enc in replies if kind == "ok"]
        notice = ok[0] if ok else None
        t.check("family: a signed request is answered with a Notice",
                isinstance(notice, dict) and "found" in notice and notice.get("tag") == TAG, short(replies))
        for name, payload in [
            ("a repeat", good),
            ("another token", auth("00" * 32, time.time_ns())),
            ("signed for another tag", auth(FAMILY_TOKEN, time.time_ns(), tag="keyring")),
            ("a stale stamp", auth(FAMILY_TOKEN, time.time_ns() - 120 * SEC)),
        ]:
            self.expect_err(f"family: {name} is unauthorised", sel, "unauthorised", payload=payload)

    def feedback(self):
        t = self.t
        loc = self.merged
        section("Feedback `invalid` as a get")
        fb = {"v": 1, "event_id": loc["event_id"], "sighting": {"node": CAM_A, "local_id": 2},
              "verdict": "invalid"}
        r = query_one(t, "feedback get", self.session, f"{P}/objects/{TAG}/feedback", enc_min(fb),
                      timeout=10.0)
        t.require("feedback get answered", r is not None)
        kind, _key, ack, _enc = r
        t.require("feedback get: reply ok (FeedbackAck)", kind == "ok", f"got {kind}: {short(ack)}")
        t.check("FeedbackAck: v, tag, event_id, verdict",
                isinstance(ack, dict) and ack.get("v") == 1 and ack.get("tag") == TAG
                and ack.get("event_id") == loc["event_id"] and ack.get("verdict") == "invalid", short(ack))
        t.check("FeedbackAck: stamp_ns filled in by the store",
                isinstance(ack, dict) and is_u(ack.get("stamp_ns"))
                and self.t0_ns - 5 * SEC <= ack["stamp_ns"] <= time.time_ns() + 5 * SEC, short(ack))
        t.check("FeedbackAck: duplicate false", isinstance(ack, dict) and ack.get("duplicate") is False, short(ack))

        section("EdgeFeedback reaches py-cam-a")
        try:
            key, data, enc = self.feedback_q.get(timeout=WAIT_S)
        except queue.Empty:
            key = None
        if t.check(f"EdgeFeedback arrives within {WAIT_S:.0f} s", key is not None):
            efb = decode(data)
            t.check("EdgeFeedback: on edge/py-cam-a/feedback", key == f"{P}/edge/{CAM_A}/feedback", key)
            t.check("EdgeFeedback: encoding application/cbor", enc.startswith("application/cbor"), enc)
            ok = isinstance(efb, dict)
            t.check("EdgeFeedback: v, tag, event_id, verdict",
                    ok and efb.get("v") == 1 and efb.get("tag") == TAG
                    and efb.get("event_id") == loc["event_id"] and efb.get("verdict") == "invalid", short(efb))
            t.check("EdgeFeedback: local_ids == [2] (py-cam-a's sighting)", ok and efb.get("local_ids") == [2],
                    short(efb))
            t.check("EdgeFeedback: other_sightings is an empty array",
                    ok and efb.get("other_sightings") == [], short(efb))
            t.check("EdgeFeedback: stamp_ns == the ack's", ok and efb.get("stamp_ns") == ack.get("stamp_ns"),
                    short(efb))
            t.check("EdgeFeedback: forward_id (the store's outbox id)", ok and is_u(efb.get("forward_id")),
                    short(efb))
            if ok and is_u(efb.get("forward_id")):
                # WIRE.md: a node acknowledges each forward it has applied.
                before = self.wait_stats(lambda s: is_u(s.get("pending_feedback"))
                                         and s["pending_feedback"] >= 1)
                owed = before.get("pending_feedback", 0) if isinstance(before, dict) else 0
                self.session.put(f"{P}/edge/{CAM_A}/feedback/ack",
                                 enc_min({"v": 1, "node": CAM_A, "forward_id": efb["forward_id"],
                                          "stamp_ns": time.time_ns()}),
                                 encoding=CBOR)
                st = self.wait_stats(lambda s: s.get("pending_feedback") == owed - 1)
                t.check("EdgeFeedbackAck: the forward leaves the outbox",
                        owed >= 1 and isinstance(st, dict) and st.get("pending_feedback") == owed - 1,
                        short(st))

        section("identical feedback is applied once")
        fb2 = dict(fb, stamp_ns=ack.get("stamp_ns"))
        r = query_one(t, "repeated feedback", self.session, f"{P}/objects/{TAG}/feedback", enc_min(fb2),
                      timeout=10.0)
        if r is not None:
            t.check("repeated feedback: ack with duplicate true",
                    r[0] == "ok" and isinstance(r[2], dict) and r[2].get("duplicate") is True, short(r))
        bad = {"v": 1, "event_id": 987654321, "sighting": {"node": "py-cam-z", "local_id": 99},
               "verdict": "valid"}
        self.expect_err("feedback on an unknown event", f"{P}/objects/{TAG}/feedback", "unknown_event",
                        payload=enc_min(bad))
        wrong_tag = dict(fb, verdict="valid")
        self.expect_err("feedback for a tag not on the event", f"{P}/objects/{OTHER_TAG}/feedback",
                        "tag_not_on_event", payload=enc_min(wrong_tag))

        section(f"objects/{TAG} after `invalid`: the older event answers")
        now_loc = self.get_location(f"get objects/{TAG} after invalid", f"{P}/objects/{TAG}")
        if now_loc:
            t.check("after invalid: the older event", sightings_set(now_loc) == {(CAM_A, 1)}
                    and now_loc.get("event_id") == getattr(self, "old_event_id", None),
                    f"observed {short(now_loc)}")
            t.check("after invalid: older position", close3(now_loc.get("position_m"), [3, 1, 0]), short(now_loc))
        self.answer = now_loc
        self.expect_err("after invalid, after=T: no_location", f"{P}/objects/{TAG}?after={self.T}",
                        "no_location")

    def history(self):
        t = self.t
        section("history")
        r = query_one(t, "history limit=1;include_invalid", self.session,
                      f"{P}/objects/{TAG}/history?limit=1;include_invalid")
        if r is not None and t.check("history: reply ok", r[0] == "ok", short(r)):
            h = r[2]
            ok = isinstance(h, dict)
            t.check("history: v, tag", ok and h.get("v") == 1 and h.get("tag") == TAG, short(h))
            t.check("history limit=1: one event", ok and isinstance(h.get("events"), list)
                    and len(h["events"]) == 1, short(h))
            t.check("history limit=1: more is true", ok and h.get("more") is True, short(h))
            if ok and h.get("events"):
                e = h["events"][0]
                t.check("history: newest first (the merged, invalid event)",
                        isinstance(e, dict) and e.get("event_id") == self.merged["event_id"]
                        and e.get("invalid") is True, short(e))
                t.check("history: event has Location fields", not location_shape(e), location_shape(e))
        r = query_one(t, "history default", self.session, f"{P}/objects/{TAG}/history")
        if r is not None and r[0] == "ok" and isinstance(r[2], dict):
            h = r[2]
            t.check("history default: hides the invalid event (1 event, more false)",
                    [e.get("event_id") for e in h.get("events", [])] == [getattr(self, "old_event_id", None)]
                    and h.get("more") is False, short(h))
        else:
            t.check("history default: reply ok", False, short(r))
        r = query_one(t, "history include_invalid=true", self.session,
                      f"{P}/objects/{TAG}/history?include_invalid=true;limit=1000")
        if r is not None and r[0] == "ok" and isinstance(r[2], dict):
            h = r[2]
            ids = [e.get("event_id") for e in h.get("events", [])]
            t.check("history include_invalid=true: both events newest first, more false",
                    ids == [self.merged["event_id"], getattr(self, "old_event_id", None)]
                    and h.get("more") is False, short(h))
            self.history_all = h
        else:
            t.check("history include_invalid=true: reply ok", False, short(r))
            self.history_all = None
        self.expect_err("history limit=0", f"{P}/objects/{TAG}/history?limit=0", "bad_parameter", "limit")
        self.expect_err("history limit=1001", f"{P}/objects/{TAG}/history?limit=1001", "bad_parameter", "limit")
        self.expect_err("history include_invalid=maybe", f"{P}/objects/{TAG}/history?include_invalid=maybe",
                        "bad_parameter", "include_invalid")

    def garbage(self):
        t = self.t
        section("garbage is counted under its reason; the store keeps answering")
        base = self.wait_stats(lambda s: True)
        t.require("stats before garbage", base is not None)
        now = time.time_ns()
        good = lambda **kw: object_event(CAM_A, 100, now - 10 * SEC, [(TAG, 0.5)], [0.5, 0.5, 0.5], **kw)  # noqa: E731
        no_stamp = good()
        del no_stamp["stamp_ns"]
        no_v = good()
        del no_v["v"]
        dup_field = (b"\xa8" + cbor2.dumps("v") + cbor2.dumps(1) + b"".join(
            cbor2.dumps(k) + cbor2.dumps(v) for k, v in good().items() if k != "v")
            + cbor2.dumps("v") + cbor2.dumps(1))
        # (name, node whose key is used, payload bytes, expected reason or None = any reason)
        cases = [
            ("random bytes", CAM_A, b"\xff" + os.urandom(40), "cbor"),
            ("wrong v (2)", CAM_A, enc_min(dict(good(), v=2)), "version"),
            ("no v", CAM_A, enc_min(no_v), "version"),
            ("NaN position", CAM_A, enc_min(dict(good(), position_m=[float("nan"), 0.0, 0.0])), "non_finite"),
            ("infinite score", CAM_A, enc_min(dict(good(), tags=[{"tag": TAG, "score": float("inf")}])),
             "non_finite"),
            ("empty tags array", CAM_A, enc_min(dict(good(), tags=[])), "empty_tags"),
            ("upper-case tag", CAM_A, enc_min(dict(good(), tags=[{"tag": "Book", "score": 0.5}])), "bad_tag"),
            ("CBOR array, not a map", CAM_A, cbor2.dumps([1, "event"]), "not_map"),
            ("missing stamp_ns", CAM_A, enc_min(no_stamp), "missing_field"),
            ("negative local_id", CAM_A, enc_min(dict(good(), local_id=-5)), "bad_field"),
            ("float local_id", CAM_A, enc_min(dict(good(), local_id=3.5)), "bad_field"),
            ("text stamp_ns", CAM_A, enc_min(dict(good(), stamp_ns=str(now))), "bad_field"),
            ("stamp 1 h ahead", CAM_A, enc_min(dict(good(), stamp_ns=now + 3600 * SEC)), "future_stamp"),
            ("node != key's node", CAM_A, enc_min(dict(good(), node=CAM_B)), "node_mismatch"),
            ("oversize (70 000 bytes)", CAM_A, enc_min(dict(good(), padding="x" * 70_000)), "oversize"),
            ("position beyond 1e6 m", CAM_A, enc_min(dict(good(), position_m=[2e6, 0, 0])), None),
            ("a field given twice", CAM_A, dup_field, None),
            ("33 tags", CAM_A, enc_min(dict(good(), tags=[{"tag": f"t{i}", "score": 0.1} for i in range(33)])), None),
            ("repeated tag", CAM_A, enc_min(dict(good(), tags=[{"tag": TAG, "score": 0.1}] * 2)), None),
            ("negative score", CAM_A, enc_min(dict(good(), tags=[{"tag": TAG, "score": -1}])), None),
            ("roo w = 0", CAM_A, enc_min(dict(good(), roo={"x": 0, "y": 0, "w": 0, "h": 1})), None),
            ("kind 'moved'", CAM_A, enc_min(dict(good(), kind="moved")), None),
        ]
        # Self-check: the case with a repeated field really repeats it.
        t.check("precondition: duplicate-field payload is well-formed CBOR",
                not isinstance(decode(dup_field), Raw))
        events_before = base.get("events")
        prev = rejected_of(base)
        for name, node, payload, reason in cases:
            self.put(node, payload)
            prev_total = sum(prev.values())
            s = self.wait_stats(lambda s: sum(rejected_of(s).values()) > prev_total or s.get("events") != events_before,
                                timeout=WAIT_S)
            cur = rejected_of(s)
            delta = {k: cur.get(k, 0) - prev.get(k, 0) for k in set(cur) | set(prev) if cur.get(k, 0) != prev.get(k, 0)}
            stored = s is not None and s.get("events") != events_before
            if reason is None:
                t.check(f"garbage '{name}': rejected (counted once)", not stored and sum(delta.values()) == 1,
                        f"observed delta {delta}, events {events_before} -> {s.get('events') if s else None}")
            else:
                t.check(f"garbage '{name}': counted as rejected.{reason}",
                        not stored and delta == {reason: 1},
                        f"observed delta {delta}, events {events_before} -> {s.get('events') if s else None}")
            if stored:
                events_before = s.get("events")
            prev = cur
        # bad_key: a well-formed event (payload node a valid id) put on a key
        # whose <node> chunk is not an id. (When the payload's node is
        # invalid too, the store reports bad_field instead: WIRE.md gives no
        # precedence between the two, so this case keeps the payload valid.)
        for name, bad_node in (("'.' in the key's node", "bad.node"), ("65-char key node", "n" * 65)):
            key = f"{P}/edge/{bad_node}/event"
            prev_total = sum(prev.values())
            self.session.put(key, enc_min(good()), encoding=CBOR,
                             congestion_control=zenoh.CongestionControl.BLOCK)
            s = self.wait_stats(lambda s: sum(rejected_of(s).values()) > prev_total
                                or s.get("events") != events_before, timeout=WAIT_S)
            cur = rejected_of(s)
            delta = {k: cur.get(k, 0) - prev.get(k, 0) for k in set(cur) | set(prev)
                     if cur.get(k, 0) != prev.get(k, 0)}
            t.check(f"garbage bad key ({name}): counted as rejected.bad_key",
                    delta == {"bad_key": 1} and s.get("events") == events_before,
                    f"observed delta {delta}, events {events_before} -> {s.get('events') if s else None}")
            prev = cur

        loc = self.get_location("store still answers after garbage", f"{P}/objects/{TAG}")
        t.check("after garbage: same answer", loc == self.answer, f"{short(loc)} vs {short(self.answer)}")
        s = self.wait_stats(lambda s: True)
        t.check("after garbage: events unchanged", s is not None and s.get("events") == self.published, short(s))

    def restart(self):
        t = self.t
        section("SIGKILL the gateway, restart it on the same db and port")
        before = get_stats(self.session)
        self.gw.kill()
        gone = wait_until(lambda: not alive_keys(self.session, f"{P}/nodes/gateway/*", 0.5), WAIT_S, 0.2)
        t.check("after SIGKILL: gateway token disappears", bool(gone))
        self.gw.start()
        stats = self.wait_gateway("restart")
        t.check("restart: events kept", stats.get("events") == self.published, short(stats))
        t.check("restart: global_events kept", stats.get("global_events") == before.get("global_events"),
                f"{short(stats)} vs {short(before)}")
        loc = self.get_location(f"restart: get objects/{TAG}", f"{P}/objects/{TAG}")
        if loc is not None and self.answer is not None:
            diff = {f: (self.answer.get(f), loc.get(f)) for f in set(loc) | set(self.answer)
                    if loc.get(f) != self.answer.get(f)}
            t.check("restart: same Location (every field)", not diff, f"differs: {diff}")
        if self.history_all is not None:
            r = query_one(t, "restart: history", self.session,
                          f"{P}/objects/{TAG}/history?include_invalid=true;limit=1000")
            t.check("restart: same history with include_invalid", r is not None and r[0] == "ok"
                    and r[2] == self.history_all, short(r))

    # ---- recorder (checks tests/interop/read_mcap.py on a real recording)

    def start_recorder(self):
        t = self.t
        section("start `homeseek record`")
        probe = self.session.declare_publisher(f"{P}/interop-probe/x")
        already = probe.matching_status.matching
        self.rec_log = open(os.path.join(self.workdir, "record.log"), "wb")
        self.recorder = subprocess.Popen(
            [self.binary, "--home", HOME, "--connect", f"tcp/127.0.0.1:{self.port}", "--no-multicast",
             "record", "--out", self.rec_path],
            stdin=subprocess.DEVNULL, stdout=self.rec_log, stderr=self.rec_log)
        if already:
            ok = wait_until(lambda: len(alive_keys(self.session, f"{P}/nodes/**")) >= 3, READY_TIMEOUT_S, 0.2)
        else:
            # Only a `homeseek/<home>/**` subscriber matches this probe key.
            ok = wait_until(lambda: probe.matching_status.matching or self.recorder.poll() is not None,
                            READY_TIMEOUT_S, 0.05) and self.recorder.poll() is None
        probe.undeclare()
        t.check("recorder subscribed", bool(ok))

    def stop_recorder(self):
        t = self.t
        section("stop the recorder; check the MCAP with read_mcap.py")
        self.recorder.send_signal(signal.SIGTERM)
        try:
            rc = self.recorder.wait(20)
        except subprocess.TimeoutExpired:
            self.recorder.kill()
            rc = self.recorder.wait(10)
        self.recorder = None
        self.rec_log.close()
        t.check("recorder exits 0 on SIGTERM", rc == 0, f"rc={rc}")
        if not t.check("recording written", os.path.isfile(self.rec_path)):
            return
        try:
            problems, counts = read_mcap.check_recording(self.rec_path, expect_min=5)
        except Exception as e:  # noqa: BLE001
            t.check("read_mcap: recording readable", False, f"{type(e).__name__}: {e}")
            return
        for topic in sorted(counts):
            print(f"   {counts[topic]:5d}  {topic}")
        t.check("read_mcap: no problems", not problems, "; ".join(problems[:10]))
        t.check("recording: py-cam-a events (older, A, A repeated)", counts.get(f"{P}/edge/{CAM_A}/event") == 3,
                short(dict(counts)))
        t.check("recording: py-cam-b event", counts.get(f"{P}/edge/{CAM_B}/event") == 1, short(dict(counts)))
        t.check("recording: the store's EdgeFeedback to py-cam-a",
                counts.get(f"{P}/edge/{CAM_A}/feedback", 0) >= 1, short(dict(counts)))
        rc = subprocess.run([sys.executable, os.path.join(os.path.dirname(os.path.abspath(__file__)),
                                                          "read_mcap.py"), self.rec_path, "--expect-min", "5"],
                            capture_output=True, text=True)
        t.check("read_mcap.py CLI exits 0", rc.returncode == 0, rc.stdout + rc.stderr)
        t.check("read_mcap.py CLI --expect-min 1000000 exits non-zero",
                subprocess.run([sys.executable, os.path.join(os.path.dirname(os.path.abspath(__file__)),
                                                             "read_mcap.py"), self.rec_path,
                                "--expect-min", "1000000"], capture_output=True).returncode != 0)

    def close(self):
        if self.recorder is not None and self.recorder.poll() is None:
            self.recorder.terminate()
            try:
                self.recorder.wait(10)
            except subprocess.TimeoutExpired:
                self.recorder.kill()
        if self.session is not None:
            try:
                self.session.close()
            except Exception:  # noqa: BLE001
                pass
        self.gw.stop()


def main():
    ap = argparse.ArgumentParser(description="homeseek wire-contract interop test (Python)")
    ap.add_argument("--homeseek", required=True, help="path to the homeseek binary")
    ap.add_argument("--keep", action="store_true", help="keep the temporary directory (db, logs)")
    ap.add_argument("--no-record", action="store_true", help="skip the `homeseek record` / MCAP part")
    args = ap.parse_args()
    binary = os.path.abspath(args.homeseek)
    if not os.access(binary, os.X_OK):
        print(f"interop: {binary} is not an executable", file=sys.stderr)
        return 2
    workdir = tempfile.mkdtemp(prefix="homeseek-interop-")
    print(f"interop: temp dir {workdir}", flush=True)
    t = Checks()
    it = Interop(t, binary, workdir, record=not args.no_record)
    try:
        it.run()
    except Fatal as e:
        print(f"interop: stopped after failed check: {e}", flush=True)
    except Exception:  # noqa: BLE001
        t.failed.append("unexpected exception")
        traceback.print_exc()
    finally:
        it.close()
    if t.failed:
        print(f"failed checks: {t.failed}")
        print(f"gateway log (last lines):\n{it.gw.tail(15)}")
        print(f"logs kept in {workdir}")
    elif not args.keep:
        shutil.rmtree(workdir, ignore_errors=True)
    print(f"interop: {t.passed} passed, {len(t.failed)} failed")
    return 0 if not t.failed else 1


if __name__ == "__main__":
    sys.exit(main())
