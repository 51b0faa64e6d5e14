#!/usr/bin/env python3
"""A simulated ROS 2 differential-drive robot on zenoh: a test fixture.

The ROS 2 robot integration test spawns this as a subprocess. It stands in for
a real robot seen through zenoh-bridge-ros2dds, so it follows that bridge's
key mapping: the ROS 2 topic `/name` is the zenoh key `name` (no leading
slash), or `PREFIX/name` with `--prefix PREFIX`. Payloads are ROS 2 CDR
(little-endian, including the 4-byte encapsulation header `00 01 00 00`),
serialised with rosbags' ROS 2 Jazzy message definitions.

    cmd_vel                      subscribed  geometry_msgs/msg/Twist
    odom                         published   nav_msgs/msg/Odometry
    camera/image_raw/compressed  published   sensor_msgs/msg/CompressedImage (--camera compressed)
    camera/image_raw             published   sensor_msgs/msg/Image, rgb8      (--camera raw)

Physics is a unicycle with no obstacles; a velocity command older than
--cmd-timeout-s counts as zero. Each camera frame is fetched from the test's
HTTP renderer, `GET URL?x=..&y=..&yaw=..&format=jpeg|rgb8`, with the robot's
pose in its own frame. Test hooks on plain zenoh keys: --control-key takes
`silence-odom`, `silence-camera`, `resume` or `teleport X,Y,YAW` (carried
elsewhere, in its own frame); --estop-key is only logged; a
liveliness token on --alive-key is declared once everything else is.
Exits 0 on SIGTERM, SIGINT or end of stdin. --log writes JSON lines.
"""

import argparse
import json
import math
import os
import signal
import sys
import threading
import time
import urllib.parse
import urllib.request
from typing import Any, Callable, Optional, TextIO

import numpy as np
import zenoh
from rosbags.typesys import Stores, get_typestore

TS = get_typestore(Stores.ROS2_JAZZY)
T = TS.types
TWIST = "geometry_msgs/msg/Twist"
ODOM = "nav_msgs/msg/Odometry"
COMPRESSED = "sensor_msgs/msg/CompressedImage"
IMAGE = "sensor_msgs/msg/Image"


class Log:
    """JSON-lines event log, flushed after each line; a no-op without a file."""

    def __init__(self, path: Optional[str]) -> None:
        self.f: Optional[TextIO] = open(path, "a", encoding="utf-8") if path else None
        self.lock = threading.Lock()

    def __call__(self, event: str, **fields: Any) -> None:
        if self.f is None:
            return
        line = json.dumps({"t": time.time(), "event": event, **fields})
        with self.lock:
            self.f.write(line + "\n")
            self.f.flush()


def warn(msg: str) -> None:
    print(f"sim_robot: {msg}", file=sys.stderr, flush=True)


def wrap(yaw: float) -> float:
    """Wrap an angle into (-pi, pi]."""
    return math.pi - ((math.pi - yaw) % (2 * math.pi))


def stamp() -> Any:
    ns = time.time_ns()
    return T["builtin_interfaces/msg/Time"](sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def header(frame_id: str) -> Any:
    return T["std_msgs/msg/Header"](stamp=stamp(), frame_id=frame_id)


class Robot:
    """Pose, latest command and publishing switches, shared by the threads."""

    def __init__(self, args: argparse.Namespace, log: Log) -> None:
        self.args, self.log = args, log
        self.lock = threading.Lock()
        self.x, self.y, self.yaw = args.start
        self.v = self.w = 0.0  # effective velocity, after the command timeout
        self.cmd = (0.0, 0.0, -math.inf)  # (v, w, monotonic time received)
        self.odom_on = self.camera_on = True
        self.bad_cmd_vel = 0
        self.stop = threading.Event()

    # --- zenoh callbacks (run on zenoh's threads; keep them short) ---
    def on_cmd_vel(self, sample: zenoh.Sample) -> None:
        try:
            msg = TS.deserialize_cdr(sample.payload.to_bytes(), TWIST)
            v, w = float(msg.linear.x), float(msg.angular.z)
        except Exception as exc:  # any undecodable payload: count it, never fatal
            with self.lock:
                self.bad_cmd_vel += 1
                n = self.bad_cmd_vel
            warn(f"undecodable cmd_vel #{n}: {exc}")
            self.log("bad_cmd_vel", error=str(exc))
            return
        with self.lock:
            self.cmd = (v, w, time.monotonic())
        self.log("cmd_vel", v=v, w=w)

    def on_estop(self, _sample: zenoh.Sample) -> None:
        self.log("estop")

    def on_control(self, sample: zenoh.Sample) -> None:
        what = sample.payload.to_bytes().decode("utf-8", "replace").strip()
        with self.lock:
            if what == "silence-odom":
                self.odom_on = False
            elif what == "silence-camera":
                self.camera_on = False
            elif what == "resume":
                self.odom_on = self.camera_on = True
            elif what.startswith("teleport "):
                # Carried elsewhere by a person: `teleport X,Y,YAW`.
                try:
                    self.x, self.y, self.yaw = parse_start(what[len("teleport "):])
                except (ValueError, argparse.ArgumentTypeError) as exc:
                    warn(f"bad teleport {what!r}: {exc}")
            else:
                warn(f"unknown control {what!r}")
        self.log("control", what=what)

    # --- threads ---
    def every(self, hz: float, step: Callable[[], None]) -> None:
        """Call step() at hz until stopped; a late tick restarts the schedule."""
        period, due = 1.0 / hz, time.monotonic()
        while not self.stop.is_set():
            try:
                step()
            except Exception as exc:  # a fixture thread must not die silently
                warn(f"{step.__name__}: {exc!r}")
            due += period
            now = time.monotonic()
            if due < now:
                due = now
            self.stop.wait(due - now)

    def physics(self) -> None:
        last = time.monotonic()
        next_pose_log = 0.0

        def step() -> None:
            nonlocal last, next_pose_log
            now = time.monotonic()
            dt, last = now - last, now
            with self.lock:
                v, w, at = self.cmd
                if now - at > self.args.cmd_timeout_s:
                    v = w = 0.0
                self.x += v * math.cos(self.yaw) * dt
                self.y += v * math.sin(self.yaw) * dt
                self.yaw = wrap(self.yaw + w * dt)
                self.v, self.w = v, w
                pose = (self.x, self.y, self.yaw)
            if now >= next_pose_log:
                next_pose_log = now + 0.5
                self.log("pose", x=pose[0], y=pose[1], yaw=pose[2])

        step.__name__ = "physics"
        self.every(self.args.physics_hz, step)

    def odom(self, pub: zenoh.Publisher) -> None:
        def step() -> None:
            with self.lock:
                if not self.odom_on:
                    return
                x, y, yaw, v, w = self.x, self.y, self.yaw, self.v, self.w
            vec = T["geometry_msgs/msg/Vector3"]
            msg = T[ODOM](
                header=header("odom"),
                child_frame_id="base_link",
                pose=T["geometry_msgs/msg/PoseWithCovariance"](
                    pose=T["geometry_msgs/msg/Pose"](
                        position=T["geometry_msgs/msg/Point"](x=x, y=y, z=0.0),
                        orientation=T["geometry_msgs/msg/Quaternion"](
                            x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))),
                    covariance=np.zeros(36, dtype=np.float64)),
                twist=T["geometry_msgs/msg/TwistWithCovariance"](
                    twist=T[TWIST](linear=vec(x=v, y=0.0, z=0.0), angular=vec(x=0.0, y=0.0, z=w)),
                    covariance=np.zeros(36, dtype=np.float64)))
            pub.put(bytes(TS.serialize_cdr(msg, ODOM)))

        step.__name__ = "odom"
        self.every(self.args.odom_hz, step)

    def camera(self, pub: zenoh.Publisher) -> None:
        raw = self.args.camera == "raw"
        sep = "&" if "?" in self.args.render else "?"

        def step() -> None:
            with self.lock:
                if not self.camera_on:
                    return
                x, y, yaw = self.x, self.y, self.yaw
            query = urllib.parse.urlencode(
                {"x": repr(x), "y": repr(y), "yaw": repr(yaw), "format": "rgb8" if raw else "jpeg"})
            try:
                with urllib.request.urlopen(f"{self.args.render}{sep}{query}", timeout=2.0) as r:
                    body = r.read()
                    width, height = int(r.headers.get("X-Width", 0)), int(r.headers.get("X-Height", 0))
                if raw and (width <= 0 or height <= 0 or len(body) != width * height * 3):
                    raise ValueError(f"rgb8 frame of {len(body)} bytes for {width}x{height}")
            except Exception as exc:  # renderer trouble skips this frame only
                warn(f"render failed, frame skipped: {exc}")
                return
            data = np.frombuffer(body, dtype=np.uint8)
            if raw:
                msg = T[IMAGE](header=header("camera"), height=height, width=width, encoding="rgb8",
                               is_bigendian=0, step=3 * width, data=data)
                pub.put(bytes(TS.serialize_cdr(msg, IMAGE)))
            else:
                msg = T[COMPRESSED](header=header("camera"), format="jpeg", data=data)
                pub.put(bytes(TS.serialize_cdr(msg, COMPRESSED)))

        step.__name__ = "camera"
        self.every(self.args.camera_hz, step)

    def watch_stdin(self) -> None:
        try:
            while os.read(sys.stdin.fileno(), 4096):
                pass
        except OSError:
            pass
        self.stop.set()


def parse_start(text: str) -> tuple[float, float, float]:
    parts = text.split(",")
    if len(parts) != 3:
        raise argparse.ArgumentTypeError("expected X,Y,YAW")
    x, y, yaw = (float(p) for p in parts)
    return x, y, yaw


def parse_args(argv: list[str]) -> argparse.Namespace:
    p = argparse.ArgumentParser(description="Simulated ROS 2 diff-drive robot on zenoh (test fixture).")
    p.add_argument("--connect", required=True, help="zenoh endpoint, e.g. tcp/127.0.0.1:7447")
    p.add_argument("--prefix", default="", help="namespace prefix of every ROS 2 key")
    p.add_argument("--start", type=parse_start, default=(0.0, 0.0, 0.0), help="X,Y,YAW (m, m, rad)")
    p.add_argument("--render", default=None, help="URL of the test's HTTP renderer (no camera without it)")
    p.add_argument("--camera", choices=("compressed", "raw"), default="compressed")
    p.add_argument("--odom-hz", type=float, default=30.0)
    p.add_argument("--camera-hz", type=float, default=8.0)
    p.add_argument("--physics-hz", type=float, default=100.0)
    p.add_argument("--cmd-timeout-s", type=float, default=0.5)
    p.add_argument("--estop-key", default=None)
    p.add_argument("--control-key", default="sim/robot/control")
    p.add_argument("--alive-key", default="sim/robot/alive")
    p.add_argument("--log", default=None, help="JSON-lines event log")
    # Let "--start -1,0,0" through: argparse would take "-1,0,0" for an option.
    fixed, i = [], 0
    while i < len(argv):
        if argv[i] == "--start" and i + 1 < len(argv):
            fixed.append(f"--start={argv[i + 1]}")
            i += 2
        else:
            fixed.append(argv[i])
            i += 1
    return p.parse_args(fixed)


def main(argv: list[str]) -> int:
    args = parse_args(argv)
    log = Log(args.log)
    robot = Robot(args, log)
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: robot.stop.set())

    def key(name: str) -> str:
        return f"{args.prefix}/{name}" if args.prefix else name

    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("connect/endpoints", json.dumps([args.connect]))
    conf.insert_json5("listen/endpoints", "[]")
    conf.insert_json5("scouting/multicast/enabled", "false")
    session = zenoh.open(conf)

    subs = [session.declare_subscriber(key("cmd_vel"), robot.on_cmd_vel),
            session.declare_subscriber(args.control_key, robot.on_control)]
    if args.estop_key:
        subs.append(session.declare_subscriber(args.estop_key, robot.on_estop))
    odom_pub = session.declare_publisher(key("odom"))
    cam_key = key("camera/image_raw" if args.camera == "raw" else "camera/image_raw/compressed")
    cam_pub = session.declare_publisher(cam_key)
    token = session.liveliness().declare_token(args.alive_key)
    log("ready")

    threads = [threading.Thread(target=robot.physics, name="physics", daemon=True),
               threading.Thread(target=robot.odom, args=(odom_pub,), name="odom", daemon=True),
               threading.Thread(target=robot.camera, args=(cam_pub,), name="camera", daemon=True)]
    if args.render is None:
        warn("no --render URL: no camera frames")
        threads.pop()
    for t in threads:
        t.start()
    threading.Thread(target=robot.watch_stdin, name="stdin", daemon=True).start()

    while not robot.stop.wait(0.2):
        pass
    for t in threads:
        t.join(timeout=3.0)  # the camera may be inside a 2 s render request
    token.undeclare()
    for s in subs:
        s.undeclare()
    odom_pub.undeclare()
    cam_pub.undeclare()
    session.close()
    if robot.bad_cmd_vel:
        warn(f"{robot.bad_cmd_vel} undecodable cmd_vel payloads in all")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
