"""Fleet throughput: logs per second replayed serially in Python, on a Dask LocalCluster of 2 workers, and by the
CLI with --jobs 1 and --jobs 2, on the same files in the same run (BENCHMARKS.md, "Fleets").

The logs are copies of one long ROS 2 log made from the bundled BROAD excerpt by scripts/make_sample_mcap.py
(--long, the excerpt repeated with stamps continuing: 286 Hz IMU + magnetometer). Each copy is replayed in full and
its output written, as a user's fleet run would.

Usage: python python/benchmarks/fleet.py [--logs 8] [--minutes 20] [--cli target/release/liefuse]
       (needs the liefuse wheel with the fleet extra, and mcap + mcap-ros2-support for the log generator)
"""

import argparse
import os
import pathlib
import shutil
import subprocess
import sys
import tempfile
import time

import liefuse

REPO = pathlib.Path(__file__).resolve().parents[2]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--logs", type=int, default=8)
    ap.add_argument("--minutes", type=float, default=20.0)
    ap.add_argument("--cli", default=str(REPO / "target" / "release" / "liefuse"))
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    work = pathlib.Path(tempfile.mkdtemp(prefix="liefuse-fleet-"))
    try:
        long_log = work / "long.mcap"
        repeat = max(1, round(args.minutes * 60 / 20))  # the excerpt is 20 s
        subprocess.run([sys.executable, str(REPO / "scripts" / "make_sample_mcap.py"), "--long", str(long_log),
                        "--repeat", str(repeat)], check=True, capture_output=True)
        logs = []
        for k in range(args.logs):
            p = work / "logs" / f"log_{k:03d}.mcap"
            p.parent.mkdir(exist_ok=True)
            shutil.copyfile(long_log, p)
            logs.append(str(p))
        size_mb = long_log.stat().st_size / 1e6
        one = liefuse.replay(logs[0])
        duration_s = one["summary"]["duration_s"]
        print(f"{args.logs} logs of {duration_s / 60:.1f} min, {size_mb:.1f} MB, "
              f"{one['summary']['messages_read']} messages each; {os.cpu_count()} cores")
        rows = []

        def report(name, seconds, extra=""):
            rate = args.logs / seconds
            rows.append((name, seconds, rate))
            print(f"  {name:<34} {seconds:7.2f} s  {rate:6.3f} logs/s  {seconds / args.logs:6.3f} s/log"
                  f"  {args.logs * size_mb / seconds:6.1f} MB/s{extra}")

        t = time.perf_counter()
        serial = liefuse.fleet.process(logs, client="serial", out_dir=work / "out_serial")
        report("Python, serial (client='serial')", time.perf_counter() - t)

        from dask.distributed import Client, LocalCluster

        t0 = time.perf_counter()
        cluster = LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True, dashboard_address=None)
        client = Client(cluster)
        client.run(lambda: __import__("liefuse"))  # the workers import the wheel before the clock starts
        started = time.perf_counter() - t0
        t = time.perf_counter()
        dask_table = liefuse.fleet.process(logs, client, out_dir=work / "out_dask")
        report(f"Dask LocalCluster, {args.workers} workers", time.perf_counter() - t,
               f"  (cluster start {started:.2f} s, not counted)")
        client.close()
        cluster.close()
        t = time.perf_counter()
        default_cluster = liefuse.fleet.process(logs, out_dir=work / "out_default", n_workers=args.workers)
        report(f"fleet.process(), own cluster of {args.workers}", time.perf_counter() - t, "  (start counted)")
        for jobs in (1, 2):
            t = time.perf_counter()
            subprocess.run([args.cli, "replay", *logs, "-o", str(work / f"out_cli{jobs}"), "--jobs", str(jobs)],
                           check=True, capture_output=True)
            report(f"CLI, --jobs {jobs}", time.perf_counter() - t)
        same = all(list(serial[c]) == list(t[c]) for t in (dask_table, default_cluster)
                   for c in liefuse.fleet.COLUMNS if c != "output")
        print(f"  tables equal across engines: {same}")
        per_log = rows[0][1] / args.logs
        print(f"on paper, 10 000 logs of {duration_s / 60:.0f} min ({10_000 * size_mb / 1e3:.0f} GB): "
              f"{10_000 * per_log / 3600:.2f} core-hours at the serial per-log time ({per_log:.3f} s); "
              f"{10_000 * per_log / 100 / 60:.1f} min on 100 single-core workers")
        return 0 if same else 1
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
