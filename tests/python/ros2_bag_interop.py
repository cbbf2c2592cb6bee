"""Interop of fitam's rosbag2 MCAP import/export with an implementation nobody here wrote:
PyPI's `mcap` + `mcap-ros2-support` (no ROS installation).

  write BAG EXPECTED.json   write a ROS 2 bag with mcap_ros2.writer and the real .msg texts
                            (fitam-bag/msg): /tf_static, /odom (Odometry, 10 Hz), images as
                            sensor_msgs/Image (bgr8) and sensor_msgs/CompressedImage (png),
                            CameraInfo, an OccupancyGrid in `odom`; and what fitam must import
  check-import LOG EXPECTED.json
                            the drive log `fitam import` made of it: frames, poses, pixels and
                            map cells as the writer knows them
  seed BAG                  a tiny uncompressed bag of every kind fitam imports (the fuzz
                            target's seed, fuzz/corpus/mcap_import/seed.mcap)
  check-export BAG LOG      decode every message of a bag `fitam collect --mcap` wrote with
                            mcap_ros2.decoder, and check counts and values against its drive log
"""

import json
import math
import os
import re
import struct
import sys
import zlib
from collections import deque

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from mcap_ros2.writer import Writer

MSG_DIR = os.path.join(os.path.dirname(__file__), "..", "..", "fitam-bag", "msg")
PRIMITIVES = {
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
    "int32", "uint32", "int64", "uint64", "string", "wstring",
}


def msgdef(datatype):
    """The rosbag2-style concatenated definition of `pkg/msg/Type`, from the .msg files."""
    pkg, _, name = datatype.split("/")
    root = f"{pkg}/{name}"

    def text(full):
        p, t = full.split("/")
        with open(os.path.join(MSG_DIR, p, t + ".msg")) as f:
            return f.read()

    out, seen, queue = text(root), [root], deque([root])
    while queue:
        full = queue.popleft()
        p = full.split("/")[0]
        for line in text(full).splitlines():
            line = line.split("#")[0].strip()
            if not line:
                continue
            base = re.split(r"[\[<]", line.split()[0])[0]
            if base in PRIMITIVES:
                continue
            dep = base.replace("/msg/", "/") if "/" in base else (
                "std_msgs/Header" if base == "Header" else f"{p}/{base}")
            if dep not in seen:
                seen.append(dep)
                queue.append(dep)
                out += ("" if out.endswith("\n") else "\n") + "=" * 80 + f"\nMSG: {dep}\n" + text(dep)
    return out


def stamp(ns):
    return {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}


def png_rgb(width, height, rgb):
    """A PNG (filter 0 rows) of RGB8 pixels."""
    raw = b"".join(b"\x00" + rgb[r * width * 3:(r + 1) * width * 3] for r in range(height))

    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b"")


def read_png_rgb(path):
    """RGB8 pixels of a non-interlaced 8-bit RGB PNG (any row filters)."""
    with open(path, "rb") as f:
        data = f.read()
    assert data[:8] == b"\x89PNG\r\n\x1a\n", path
    pos, idat, w = 8, b"", 0
    while pos < len(data):
        (n,) = struct.unpack(">I", data[pos:pos + 4])
        kind, body = data[pos + 4:pos + 8], data[pos + 8:pos + 8 + n]
        if kind == b"IHDR":
            w, h, depth, colour, _, _, interlace = struct.unpack(">IIBBBBB", body)
            assert (depth, colour, interlace) == (8, 2, 0), (depth, colour, interlace)
        elif kind == b"IDAT":
            idat += body
        pos += 12 + n
    raw, stride, out, prev = zlib.decompress(idat), w * 3, bytearray(), bytearray(w * 3)
    for r in range(h):
        ftype, line = raw[r * (stride + 1)], bytearray(raw[r * (stride + 1) + 1:(r + 1) * (stride + 1)])
        for i in range(stride):
            a = line[i - 3] if i >= 3 else 0
            b = prev[i]
            c = prev[i - 3] if i >= 3 else 0
            if ftype == 1:
                line[i] = (line[i] + a) & 255
            elif ftype == 2:
                line[i] = (line[i] + b) & 255
            elif ftype == 3:
                line[i] = (line[i] + (a + b) // 2) & 255
            elif ftype == 4:
                p = a + b - c
                pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
                line[i] = (line[i] + (a if pa <= pb and pa <= pc else b if pb <= pc else c)) & 255
        out += line
        prev = line
    return w, h, bytes(out)


def read_cost(path):
    """The `cost` tensor of map.safetensors as a flat list."""
    with open(path, "rb") as f:
        data = f.read()
    (n,) = struct.unpack("<Q", data[:8])
    meta = json.loads(data[8:8 + n])
    start, end = meta["cost"]["data_offsets"]
    raw = data[8 + n + start:8 + n + end]
    return list(struct.unpack(f"<{len(raw) // 4}f", raw))


# The drive the writer records (all of it known here).
W, H, FX, FY, CX, CY = 64, 48, 50.0, 50.0, 33.5, 23.5
MOUNT = (0.3, 0.0, 1.4)  # base_link → camera_optical_frame
ODOM_IN_MAP = (10.0, 5.0)
GRID_RES, GRID_N, GRID_ORIGIN = 0.5, 20, -5.25
S = 1_000_000_000
T0 = 1_750_000_000 * S


def base_pose(t):
    return 2.0 * t, 1.0 * t, 0.3 + 0.1 * t


def pixel(r, c, k):
    return ((c * 4 + k) % 256, (r * 5) % 256, (k * 40) % 256)


def cell_value(c, r):
    if (c + r) % 9 == 0:
        return -1
    return (c * 7 + r * 3) % 101


def cost_of(v):
    # fitam's default Nav2 mapping: 0 → 0.2 s/m … 98 → 2 s/m, ≥ 99 lethal, −1 unknown.
    if v < 0:
        return None
    if v >= 99:
        return "inf"
    return 0.2 + 1.8 * v / 98.0


def write(bag, expected_path):
    w = Writer(open(bag, "wb"), chunk_size=64 * 1024)
    sch = {t: w.register_msgdef(t, msgdef(t)) for t in [
        "tf2_msgs/msg/TFMessage", "nav_msgs/msg/Odometry", "sensor_msgs/msg/Image",
        "sensor_msgs/msg/CompressedImage", "sensor_msgs/msg/CameraInfo",
        "nav_msgs/msg/OccupancyGrid"]}
    quat = lambda yaw: {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2), "w": math.cos(yaw / 2)}
    w.write_message("/tf_static", sch["tf2_msgs/msg/TFMessage"], {"transforms": [
        {"header": {"stamp": stamp(T0), "frame_id": "base_link"}, "child_frame_id": "camera_optical_frame",
         "transform": {"translation": dict(zip("xyz", MOUNT)),
                       "rotation": {"x": -0.5, "y": 0.5, "z": -0.5, "w": 0.5}}},
        {"header": {"stamp": stamp(T0), "frame_id": "map"}, "child_frame_id": "odom",
         "transform": {"translation": {"x": ODOM_IN_MAP[0], "y": ODOM_IN_MAP[1], "z": 0.0},
                       "rotation": quat(0.0)}}]}, log_time=T0)
    info = {"header": {"stamp": stamp(T0), "frame_id": "camera_optical_frame"}, "height": H, "width": W,
            "distortion_model": "plumb_bob", "d": [0.0] * 5,
            "k": [FX, 0.0, CX, 0.0, FY, CY, 0.0, 0.0, 1.0], "r": [1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0],
            "p": [FX, 0.0, CX, 0.0, 0.0, FY, CY, 0.0, 0.0, 0.0, 1.0, 0.0], "binning_x": 0, "binning_y": 0,
            "roi": {"x_offset": 0, "y_offset": 0, "height": 0, "width": 0, "do_rectify": False}}
    w.write_message("/camera/camera_info", sch["sensor_msgs/msg/CameraInfo"], info, log_time=T0)
    frames = []
    # Odometry every 0.1 s from 0 to 2 s; images at 0.05 + 0.2 k (between two samples).
    events = [(k * S // 10, "odom", k) for k in range(21)] + [(S // 20 + k * S // 5, "image", k) for k in range(9)]
    events += [(S, "grid", 0)]
    for t_ns, kind, k in sorted(events):
        t = t_ns / S
        ns = T0 + t_ns
        if kind == "odom":
            x, y, yaw = base_pose(t)
            w.write_message("/odom", sch["nav_msgs/msg/Odometry"], {
                "header": {"stamp": stamp(ns), "frame_id": "odom"}, "child_frame_id": "base_link",
                "pose": {"pose": {"position": {"x": x, "y": y, "z": 0.0}, "orientation": quat(yaw)},
                         "covariance": [0.0] * 36},
                "twist": {"twist": {"linear": {"x": 0, "y": 0, "z": 0}, "angular": {"x": 0, "y": 0, "z": 0}},
                          "covariance": [0.0] * 36}}, log_time=ns)
        elif kind == "image":
            rgb = bytes(v for r in range(H) for c in range(W) for v in pixel(r, c, k))
            bgr = bytes(v for r in range(H) for c in range(W) for v in reversed(pixel(r, c, k)))
            hdr = {"stamp": stamp(ns), "frame_id": "camera_optical_frame"}
            w.write_message("/camera/image_raw", sch["sensor_msgs/msg/Image"], {
                "header": hdr, "height": H, "width": W, "encoding": "bgr8", "is_bigendian": 0,
                "step": W * 3, "data": bgr}, log_time=ns)
            w.write_message("/camera/image/compressed", sch["sensor_msgs/msg/CompressedImage"], {
                "header": hdr, "format": "rgb8; png compressed rgb8", "data": png_rgb(W, H, rgb)}, log_time=ns)
            w.write_message("/camera/camera_info", sch["sensor_msgs/msg/CameraInfo"],
                            dict(info, header=hdr), log_time=ns)
            bx, by, yaw = base_pose(t)
            frames.append({
                "k": k, "time_s": t - 0.05,
                "x": ODOM_IN_MAP[0] + bx + MOUNT[0] * math.cos(yaw),
                "y": ODOM_IN_MAP[1] + by + MOUNT[0] * math.sin(yaw),
                # The principal point at continuous column 34: 60 columns kept from column 4.
                "left_yaw": yaw + math.atan(30.0 / FX),
                "pixels": [[r, c, list(pixel(r, c + 4, k))] for r, c in [(0, 0), (5, 7), (47, 59)]],
            })
        else:
            data = [cell_value(c, r) for r in range(GRID_N) for c in range(GRID_N)]
            w.write_message("/local_costmap/costmap", sch["nav_msgs/msg/OccupancyGrid"], {
                "header": {"stamp": stamp(ns), "frame_id": "odom"},
                "info": {"map_load_time": stamp(ns), "resolution": GRID_RES, "width": GRID_N, "height": GRID_N,
                         "origin": {"position": {"x": GRID_ORIGIN, "y": GRID_ORIGIN, "z": 0.0},
                                    "orientation": quat(0.0)}},
                "data": data}, log_time=ns)
    w.finish()
    # Grid cell (c, r) is centred on odom (−5 + c/2, −5 + r/2) = map cell (10 + c, r) at 0.5 m.
    cells = [[10 + c, r, cost_of(cell_value(c, r))] for r in range(GRID_N) for c in range(GRID_N)]
    with open(expected_path, "w") as f:
        json.dump({"frames": frames, "cells": cells, "width": W - 4, "height": H,
                   "fov": 2 * math.atan(30.0 / FX), "camera_height": MOUNT[2]}, f)
    print(f"wrote {bag}: {len(frames)} images on two topics, 21 odometry samples, 1 costmap")


def seed(bag):
    from mcap.writer import CompressionType

    w = Writer(open(bag, "wb"), chunk_size=512, compression=CompressionType.NONE)
    sch = {t: w.register_msgdef(t, msgdef(t)) for t in [
        "tf2_msgs/msg/TFMessage", "nav_msgs/msg/Odometry", "sensor_msgs/msg/Image",
        "sensor_msgs/msg/CameraInfo", "nav_msgs/msg/OccupancyGrid"]}
    hdr = lambda ns, frame: {"stamp": stamp(ns), "frame_id": frame}
    w.write_message("/tf_static", sch["tf2_msgs/msg/TFMessage"], {"transforms": [
        {"header": hdr(0, "base_link"), "child_frame_id": "cam",
         "transform": {"translation": {"x": 0.0, "y": 0.0, "z": 1.0},
                       "rotation": {"x": -0.5, "y": 0.5, "z": -0.5, "w": 0.5}}}]}, log_time=0)
    w.write_message("/camera/camera_info", sch["sensor_msgs/msg/CameraInfo"], {
        "header": hdr(0, "cam"), "height": 2, "width": 4, "distortion_model": "plumb_bob", "d": [],
        "k": [2.0, 0.0, 1.5, 0.0, 4.0, 0.5, 0.0, 0.0, 1.0], "r": [0.0] * 9, "p": [0.0] * 12,
        "binning_x": 0, "binning_y": 0,
        "roi": {"x_offset": 0, "y_offset": 0, "height": 0, "width": 0, "do_rectify": False}}, log_time=0)
    for k in range(2):
        ns = k * S // 10
        w.write_message("/odom", sch["nav_msgs/msg/Odometry"], {
            "header": hdr(ns, "odom"), "child_frame_id": "base_link",
            "pose": {"pose": {"position": {"x": float(k), "y": 0.0, "z": 0.0},
                              "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}, "covariance": [0.0] * 36},
            "twist": {"twist": {"linear": {"x": 0, "y": 0, "z": 0}, "angular": {"x": 0, "y": 0, "z": 0}},
                      "covariance": [0.0] * 36}}, log_time=ns)
        w.write_message("/camera/image_raw", sch["sensor_msgs/msg/Image"], {
            "header": hdr(ns + S // 20, "cam"), "height": 2, "width": 4, "encoding": "rgb8", "is_bigendian": 0,
            "step": 12, "data": bytes(range(24))}, log_time=ns)
        w.write_message("/local_costmap/costmap", sch["nav_msgs/msg/OccupancyGrid"], {
            "header": hdr(ns, "odom"),
            "info": {"map_load_time": stamp(0), "resolution": 1.0, "width": 2, "height": 2,
                     "origin": {"position": {"x": -1.0, "y": -1.0, "z": 0.0},
                                "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}},
            "data": [0, 50, 100, -1]}, log_time=ns)
    w.finish()


def check_import(log, expected_path):
    with open(expected_path) as f:
        exp = json.load(f)
    with open(os.path.join(log, "drivelog.json")) as f:
        meta = json.load(f)
    frames = meta["frames"]
    assert len(frames) == len(exp["frames"]), (len(frames), len(exp["frames"]))
    cam = meta["camera"]["intrinsics"]
    assert (cam["width"], cam["height"]) == (exp["width"], exp["height"]), cam
    assert abs(cam["model"]["Forward"]["fov"] - exp["fov"]) < 1e-6, cam
    assert abs(cam["camera_height"] - exp["camera_height"]) < 1e-6, cam
    for got, want in zip(frames, exp["frames"]):
        for key, tol in [("x", 1e-4), ("y", 1e-4), ("left_yaw", 1e-5), ("time_s", 1e-9)]:
            assert abs(got[key] - want[key]) < tol, (key, got, want)
        w, h, rgb = read_png_rgb(os.path.join(log, got["file"]))
        assert (w, h) == (exp["width"], exp["height"])
        for r, c, px in want["pixels"]:
            at = (r * w + c) * 3
            assert list(rgb[at:at + 3]) == px, (got["file"], r, c, list(rgb[at:at + 3]), px)
    m = meta["map"]
    assert m["resolution"] == 0.5, m
    cost = read_cost(os.path.join(log, "map.safetensors"))
    for i, j, want in exp["cells"]:
        x, y = i - m["origin"][0], j - m["origin"][1]
        got = cost[y * m["width"] + x]
        if want is None:
            assert math.isnan(got), (i, j, got)
        elif want == "inf":
            assert got == math.inf, (i, j, got)
        else:
            assert abs(got - want) < 1e-6, (i, j, got, want)
    print(f"{log}: {len(frames)} frames, poses, pixels and {len(exp['cells'])} map cells as written")


def check_export(bag, log):
    with open(os.path.join(log, "drivelog.json")) as f:
        meta = json.load(f)
    counts, first_pose = {}, None
    with open(bag, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, message, msg in reader.iter_decoded_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if channel.topic == "/odom" and first_pose is None:
                first_pose = msg.pose.pose
            if channel.topic == "/camera/image/compressed":
                assert msg.format.endswith("png compressed rgb8") and bytes(msg.data[:4]) == b"\x89PNG", msg.format
            if channel.topic == "/camera/camera_info":
                assert (msg.width, msg.height) == (meta["camera"]["width"], meta["camera"]["height"])
                assert msg.k[0] > 0 and msg.k[4] > 0 and msg.k[8] == 1.0
            if channel.topic == "/local_costmap/grid_map":
                rows = round(msg.info.length_x / msg.info.resolution)
                cols = round(msg.info.length_y / msg.info.resolution)
                assert list(msg.layers) == ["cost", "cover"], msg.layers
                assert all(len(a.data) == rows * cols for a in msg.data)
                assert msg.data[0].layout.dim[0].label == "column_index"
                assert any(not math.isnan(v) for v in msg.data[0].data)
            if channel.topic == "/tf_static":
                assert msg.transforms[0].child_frame_id == "camera_optical_frame"
    n = len(meta["frames"])
    for topic in ["/odom", "/tf", "/camera/camera_info", "/camera/image/compressed"]:
        assert counts.get(topic) == n, (topic, counts.get(topic), n)
    assert counts.get("/tf_static") == 1 and counts.get("/local_costmap/grid_map", 0) > 0, counts
    f0 = meta["frames"][0]
    assert abs(first_pose.position.x - f0["x"]) < 1e-6 and abs(first_pose.position.y - f0["y"]) < 1e-6
    yaw = 2 * math.atan2(first_pose.orientation.z, first_pose.orientation.w)
    assert abs(math.remainder(yaw - f0["left_yaw"], 2 * math.pi)) < 1e-6, (yaw, f0)
    print(f"{bag}: mcap_ros2 decoded all {sum(counts.values())} messages ({counts})")


if __name__ == "__main__":
    cmd, args = sys.argv[1], sys.argv[2:]
    {"write": write, "seed": seed, "check-import": check_import, "check-export": check_export}[cmd](*args)
