#!/usr/bin/env python3
"""liefuse causal and offline (smoothed, ``update_batch(..., offline=True)``) beside VQF's ``offlineVQF`` on the BROAD
trials, same arrays, same metric as broad.py. Usage: python3 python/benchmarks/offline.py [FOLDER]"""

import pathlib
import sys

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
import broad  # noqa: E402

import liefuse  # noqa: E402


def main() -> int:
    from vqf import offlineVQF

    folder = pathlib.Path(sys.argv[1]) if len(sys.argv) > 1 else broad.DEFAULT_FOLDER
    rows = []
    for p in sorted(folder.glob("[0-9][0-9]_*.mat")):
        t = broad.load(p)
        t_ns = np.round(np.arange(len(t["gyr"])) * (1e9 / t["rate"])).astype(np.int64)
        q_c = liefuse.AttitudeFilter().update_batch(t_ns, t["gyr"], t["acc"], t["mag"])
        q_o = liefuse.AttitudeFilter().update_batch(t_ns, t["gyr"], t["acc"], t["mag"], offline=True)
        q6 = liefuse.AttitudeFilter().update_batch(t_ns, t["gyr"], t["acc"], None, offline=True)
        v = offlineVQF(t["gyr"], t["acc"], t["mag"], 1.0 / t["rate"], {})
        v6 = offlineVQF(t["gyr"], t["acc"], None, 1.0 / t["rate"], {})

        def e(q, m="total"):
            return broad.broad_errors(q, t["quat"], t["movement"])[m]

        r = (e(q_c), e(q_o), e(v["quat9D"]), e(q6, "inclination"), e(v6["quat6D"], "inclination"))
        rows.append(r)
        print(f"{p.stem[:30]:30} causal {r[0]:.2f} offline {r[1]:.2f} offlineVQF {r[2]:.2f} | "
              f"6D incl offline {r[3]:.2f} VQF {r[4]:.2f}", flush=True)
    if not rows:
        print(f"no BROAD trials (NN_*.mat) in {folder}", file=sys.stderr)
        return 2
    m = np.mean(rows, axis=0)
    print(f"mean: causal {m[0]:.3f} offline {m[1]:.3f} offlineVQF {m[2]:.3f} | "
          f"6D incl offline {m[3]:.3f} offlineVQF {m[4]:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
