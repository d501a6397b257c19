#!/usr/bin/env python3
"""Write the seed corpora of the fuzz targets (fuzz/corpus/TARGET/), from the bundled test data.

  replay_mcap      the first 0.05 s of tests/data/broad_06_excerpt_ros2.mcap and of its JSON twin, rewritten
                   unchunked and zstd-chunked by the Python mcap writer (a few KB each);
  decode_messages  one IMU and one magnetometer message, CDR and JSON (first byte: bit 0 JSON, bit 1 magnetometer);
  vio_dataset      the first rows of tests/data/openvins_udel_gore_excerpt (imu.csv, features.csv, camera.yaml,
                   groundtruth.csv joined by 0xff bytes);
  attitude_calls, msckf_calls, axyb_inputs, motion_start_calls   seeded random bytes (the harnesses map bytes to plausible values
                   most of the time).

Usage: python3 scripts/make_fuzz_corpus.py     (pip install mcap)
"""
import json
import pathlib
import random
import struct

from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

REPO = pathlib.Path(__file__).resolve().parents[1]
DATA = REPO / "tests" / "data"
CORPUS = REPO / "fuzz" / "corpus"


def put(target: str, name: str, data: bytes) -> None:
    d = CORPUS / target
    d.mkdir(parents=True, exist_ok=True)
    (d / name).write_bytes(data)


def short_mcap(source: pathlib.Path, seconds: float, compression, chunk: bool) -> bytes:
    import io

    out = io.BytesIO()
    w = Writer(out, compression=compression, use_chunking=chunk)
    w.start(profile="ros2", library="make_fuzz_corpus.py")
    schemas, channels = {}, {}
    first = None
    with open(source, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            first = message.log_time if first is None else first
            if message.log_time - first > seconds * 1e9:
                break
            if schema.id not in schemas:
                schemas[schema.id] = w.register_schema(schema.name, schema.encoding, schema.data)
            if channel.id not in channels:
                channels[channel.id] = w.register_channel(
                    channel.topic, channel.message_encoding, schemas[schema.id], channel.metadata
                )
            w.add_message(channels[channel.id], message.log_time, message.data, message.publish_time)
    w.finish()
    return out.getvalue()


def first_messages(source: pathlib.Path):
    got = {}
    with open(source, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages():
            got.setdefault(channel.topic, message.data)
            if len(got) == 2:
                break
    return got


def main() -> None:
    for src, tag in [("broad_06_excerpt_ros2.mcap", "cdr"), ("broad_06_excerpt_json.mcap", "json")]:
        put("replay_mcap", f"{tag}_plain.mcap", short_mcap(DATA / src, 0.05, CompressionType.NONE, False))
        put("replay_mcap", f"{tag}_zstd.mcap", short_mcap(DATA / src, 0.05, CompressionType.ZSTD, True))
    cdr = first_messages(DATA / "broad_06_excerpt_ros2.mcap")
    js = first_messages(DATA / "broad_06_excerpt_json.mcap")
    put("decode_messages", "imu_cdr", bytes([0]) + cdr["/imu"])
    put("decode_messages", "imu_json", bytes([1]) + js["/imu"])
    put("decode_messages", "mag_cdr", bytes([2]) + cdr["/mag"])
    put("decode_messages", "mag_json", bytes([3]) + js["/mag"])
    ex = DATA / "openvins_udel_gore_excerpt"
    parts = []
    for name, rows in [("imu.csv", 12), ("features.csv", 40), ("camera.yaml", None), ("groundtruth.csv", 6)]:
        text = (ex / name).read_text()
        if rows is not None:
            text = "".join(text.splitlines(keepends=True)[:rows])
        parts.append(text.encode())
    put("vio_dataset", "udel_gore_head", b"\xff".join(parts))
    rng = random.Random(18)
    for target, sizes in [("attitude_calls", [64, 512, 4096]), ("msckf_calls", [64, 1024, 8192]), ("axyb_inputs", [64, 256, 1024]), ("motion_start_calls", [64, 1024, 8192])]:
        for n in sizes:
            put(target, f"random_{n}", bytes(rng.getrandbits(8) for _ in range(n)))
    put("motion_start_calls", "v1_01_excerpt_first_second", motion_start_seed(DATA / "vio_v1_01_excerpt"))
    for p in sorted(CORPUS.glob("*/*")):
        print(p.relative_to(REPO), p.stat().st_size)


def motion_start_seed(folder):
    """The first 1.2 s of a simulated flight as motion_start_calls bytes (tests/fuzz_harness): IMU samples (op 4,
    a 2.5 ms step, gyro in 1e-4 rad/s, specific force minus 9.81 z in 1e-3 m/s²), every 100 ms an image (op 0) of
    up to 23 features (ids 0-22, pixels in 0.02 px from the centre 376, 240), then a solve (op 3). The harness
    reads the gyro before the specific force."""
    imu = [list(map(float, l.split(","))) for l in (folder / "imu.csv").read_text().splitlines()[1:]]
    frames = {}
    for line in (folder / "features.csv").read_text().splitlines()[1:]:
        t, fid, u, v = line.split(",")
        frames.setdefault(t, []).append((int(fid), float(u), float(v)))
    times = sorted(frames, key=float)
    ids = [fid for fid, _, _ in frames[times[1]]][:23]
    index = {fid: k for k, fid in enumerate(ids)}
    i16 = lambda x: struct.pack("<h", max(-32768, min(32767, round(x))))
    number = lambda x, scale: bytes([5]) + i16(x / scale)
    out = bytearray()
    n_imu = 0
    for k in range(1, 13):
        # The IMU samples through the first one after image k (at k·100 ms + k·100 ns on the harness's clock).
        while n_imu * 2_500_001 <= k * 100_000_100:
            g, a = imu[n_imu][1:4], imu[n_imu][4:7]
            out += bytes([4, 4]) + i16(2500)
            out += b"".join(number(x, 1e-4) for x in g)
            out += b"".join(number(x, 1e-3) for x in (a[0], a[1], a[2] - 9.81))
            n_imu += 1
        obs = [(index[fid], u, v) for fid, u, v in frames[times[k]] if fid in index]
        out += bytes([0, 4]) + i16(1000) + bytes([len(obs)])
        for fid, u, v in obs:
            out += bytes([fid]) + number(u - 376.0, 0.02) + number(v - 240.0, 0.02)
    out += bytes([3])
    return bytes(out)


if __name__ == "__main__":
    main()
