#!/usr/bin/env python3
"""100 seeded random mutations of the bundled ROS 2 log (bytes flipped, ranges duplicated or cut, a u64 overwritten),
each replayed by the command-line tool: counts the runs that die (a signal or a panic) rather than exit 0, 1 or 2.
Usage: python3 scripts/mutate_replay.py target/release/liefuse 100"""
import random, struct, subprocess, sys, os
src = open(__import__('pathlib').Path(__file__).resolve().parents[1] / 'tests/data/broad_06_excerpt_ros2.mcap','rb').read()
binp = sys.argv[1]; n = int(sys.argv[2])
crashes = 0
for seed in range(n):
    r = random.Random(seed)
    d = bytearray(src)
    kind = seed % 4
    if kind == 0:
        for _ in range(r.randint(1, 20)):
            d[r.randrange(len(d))] ^= 1 << r.randrange(8)
    elif kind == 1:
        a = r.randrange(len(d)); b = min(len(d), a + r.randint(1, 5000)); c = r.randrange(len(d))
        d[c:c] = d[a:b]
    elif kind == 2:
        a = r.randrange(len(d)); b = min(len(d), a + r.randint(1, 5000)); del d[a:b]
    else:
        # overwrite a u64 length field at a record boundary-ish position
        p = r.randrange(len(d) - 8)
        d[p:p+8] = struct.pack('<Q', r.getrandbits(r.choice([16, 32, 60, 64])))
    path = f'/tmp/liefuse-mut-m{seed}.mcap'
    open(path, 'wb').write(d)
    p = subprocess.run([binp, 'replay', path, '-o', f'/tmp/liefuse-mut-o{seed}.mcap'], capture_output=True, text=True, timeout=60)
    if p.returncode not in (0, 1, 2) or 'panicked' in p.stderr:
        crashes += 1
        print(seed, kind, p.returncode, p.stderr.strip().splitlines()[-1][:200] if p.stderr.strip() else '')
    os.remove(path)
print('crashes', crashes, 'of', n)
