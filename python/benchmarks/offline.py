#!/usr/bin/env python3
"""liefuse causal and offline (smoothed) against VQF offline on the BROAD trials in ../shared/data/broad."""
import sys, pathlib

import numpy as np
sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
import broad, liefuse
from vqf import offlineVQF
rows = []
for p in sorted((pathlib.Path(sys.argv[1]) if len(sys.argv) > 1 else broad.DEFAULT_FOLDER).glob("[0-9][0-9]_*.mat")):
    t = broad.load(p)
    t_ns = np.round(np.arange(len(t["gyr"])) * (1e9 / t["rate"])).astype(np.int64)
    q_c = liefuse.AttitudeFilter().update_batch(t_ns, t["gyr"], t["acc"], t["mag"])
    q_o = liefuse.AttitudeFilter().update_batch(t_ns, t["gyr"], t["acc"], t["mag"], offline=True)
    q6 = liefuse.AttitudeFilter().update_batch(t_ns, t["gyr"], t["acc"], None, offline=True)
    v = offlineVQF(t["gyr"], t["acc"], t["mag"], 1.0 / t["rate"], {})
    v6 = offlineVQF(t["gyr"], t["acc"], None, 1.0 / t["rate"], {})
    e = lambda q, m="total": broad.broad_errors(q, t["quat"], t["movement"])[m]
    r = (e(q_c), e(q_o), e(v["quat9D"]), e(q6, "inclination"), e(v6["quat6D"], "inclination"))
    rows.append(r)
    print(f"{p.stem[:30]:30} causal {r[0]:.2f} offline {r[1]:.2f} offlineVQF {r[2]:.2f} | 6D incl offline {r[3]:.2f} VQF {r[4]:.2f}", flush=True)
m = np.mean(rows, axis=0)
print(f"mean: causal {m[0]:.3f} offline {m[1]:.3f} offlineVQF {m[2]:.3f} | 6D incl offline {m[3]:.3f} offlineVQF {m[4]:.3f}")
